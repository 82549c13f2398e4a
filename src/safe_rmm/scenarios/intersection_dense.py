"""A dense, unsignalised four-arm intersection where the CAV crossing order matters.

The road is the paper's intersection (:func:`safe_rmm.scenarios.intersection.build_road`), but
CAVs arrive from all four arms (6-8 of them by default) and there is no signal phase: every
approach sees its box-entry line as green (``Signal.green`` holds every lane, only the
stop-line arc lengths matter, for the observation). The HDVs keep their speed through the box
(the :data:`~safe_rmm.sim.drivers.RUNNER` behaviour: they never yield), each timed to reach a
conflict point with a CAV near the time that CAV would, as in the paper's scenario. They come
from every arm too; an HDV never starts behind a CAV on the same approach lane (it would
rear-end a CAV that slows down for the box, a collision no controller of the CAV could
avoid). The episodes are long enough for every CAV to cross.

Demand knobs (item 2 of issue 16): ``n_cavs``, ``cav_spawn_range`` (how spread the arrivals
are), ``cav_speed_range`` and ``n_hdvs``. ``bench/demand.py`` measures the headroom of the
crossing order against them; of the settings measured (6-8 CAVs, spawn ranges down to
10-25 m, speeds up to 8-11 m/s, no HDVs) none beat the default clearly (6 episodes each, every
interval overlapping), so the defaults stay as first tuned.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field

from safe_rmm.config import ConfigError
from safe_rmm.scenarios import intersection_spawn
from safe_rmm.scenarios.base import Signal, Spawn
from safe_rmm.scenarios.intersection import ARMS, IntersectionConfig
from safe_rmm.sim.road import Road, project_points

TRIES = 200


class IntersectionDenseConfig(IntersectionConfig):
    """The dense intersection's parameters (fields as in :class:`IntersectionConfig`; the
    defaults are the tuned demand)."""

    name: Literal["intersection_dense"] = "intersection_dense"  # type: ignore[assignment]
    n_cavs: int = Field(6, ge=1, le=8)
    n_hdvs: int = Field(2, ge=0, le=6)
    cav_arms: tuple[str, ...] = Field(ARMS, description="arms the CAVs come from")
    hdv_arms: tuple[str, ...] = Field(ARMS, description="arms of the non-yielding HDVs")
    arm_length: float = Field(80.0, ge=20.0, description="approach length to the box [m]")
    cav_spawn_range: tuple[float, float] = Field(
        (10.0, 45.0), description="distance of a CAV from its box entry at spawn [m]"
    )
    episode_time: float = Field(16.0, gt=0)


def signal(cfg: IntersectionDenseConfig, index: dict) -> Signal:
    """No phases: every lane faces green; the entry line is at ``arm_length`` on every lane."""
    return Signal(tuple(index.values()), (), {v: cfg.arm_length for v in index.values()})


def hdv_behind_cav(road: Road, sp: Spawn, approach: dict, n_cav: int) -> bool:
    """True when an HDV starts behind a CAV on the same approach lane (arm, lane index)."""
    s = [
        float(
            project_points(
                sp.state[k : k + 1, :2], road.lanes[int(ln)].points, road.lanes[int(ln)].cum_s
            )[0][0]
        )
        for k, ln in enumerate(sp.lane)
    ]
    return any(
        approach[int(sp.lane[h])] == approach[int(sp.lane[c])] and s[h] < s[c]
        for h in range(n_cav, len(sp.lane))
        for c in range(n_cav)
    )


def spawn(
    cfg: IntersectionDenseConfig,
    road: Road,
    index: dict,
    rng: np.random.Generator,
    length: float,
    width: float,
    a_max: float,
) -> Spawn:
    """One episode's initial conditions: :func:`intersection_spawn.spawn`, redrawn while an HDV
    would start behind a CAV on its approach lane."""
    approach = {lane: (arm, i) for (arm, i, _), lane in index.items()}
    for _ in range(TRIES):
        sp = intersection_spawn.spawn(cfg, road, index, rng, length, width, a_max)
        if not hdv_behind_cav(road, sp, approach, cfg.n_cavs):
            return sp
    raise ConfigError(
        f"scenario.n_hdvs: no spawn without an HDV behind a CAV after {TRIES} "
        "tries (too many vehicles for the approach lanes)"
    )
