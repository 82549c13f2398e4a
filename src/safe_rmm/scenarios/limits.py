"""Scenario parameters that the truth model would silently clip, refused instead.

The truth model (:mod:`safe_rmm.sim.dynamics`) limits every vehicle's acceleration to
``[vehicle.a_min, vehicle.a_max]`` and its speed to ``vehicle.v_max``; the HDV drivers clip their
commands to the same range. A scenario asking for more (a stop-and-go vehicle braking harder than
``-a_min``, a speed limit above ``v_max``) would run something other than what it says, so
:func:`clipped_fields` names such fields and the run config refuses them.
"""

from __future__ import annotations


def clipped_fields(scenario, vehicle, drivers) -> list[str]:
    """Messages ``"scenario.FIELD (value) exceeds ..."`` for every parameter of ``scenario``
    (and the IDM's ``drivers``) that ``vehicle``'s limits would clip; empty when none."""
    out = []
    limits = {"speed_limit": vehicle.v_max}
    if scenario.name == "highway":
        limits.update(stop_go_decel=-vehicle.a_min, stop_go_reaccel=vehicle.a_max)
    names = {
        "speed_limit": "vehicle.v_max",
        "stop_go_decel": "-vehicle.a_min",
        "stop_go_reaccel": "vehicle.a_max",
    }
    for field, cap in limits.items():
        value = getattr(scenario, field)
        if value > cap + 1e-12:
            out.append(
                f"scenario.{field} ({value}) exceeds what the truth model allows "
                f"({names[field]} = {cap}); it would be clipped silently"
            )
    if drivers.idm_a_max > vehicle.a_max + 1e-12:
        out.append(
            f"drivers.idm_a_max ({drivers.idm_a_max}) exceeds vehicle.a_max "
            f"({vehicle.a_max}); it would be clipped silently"
        )
    return out
