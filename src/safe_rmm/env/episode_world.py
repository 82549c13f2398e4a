"""The true world of one episode, built from its spawn: HDVs driven by the built-in drivers
(IDM, MOBIL, runners, stop-and-go) or, with ``env.backend = "sumo"``, by SUMO.

Positions in m, speeds in m/s; ``cfg.env.substep`` [s] is the truth model's integration step.
"""

from __future__ import annotations

from typing import cast

import numpy as np

from safe_rmm.env.sections import EnvSections
from safe_rmm.scenarios import Layout, Spawn
from safe_rmm.sim.drivers import HdvDrivers, StopGo
from safe_rmm.sim.world import HDV, World


def build_world(
    cfg: EnvSections, layout: Layout, sp: Spawn, drivers_ss: np.random.SeedSequence
) -> World:
    """The world at spawn ``sp``; ``drivers_ss`` is the stream reserved for stochastic HDV
    behaviour (SUMO's seed in the sumo backend; unused by today's built-in drivers)."""
    hdv = np.nonzero(sp.kind == HDV)[0]
    world: World
    if cfg.env.backend == "sumo":  # HDVs driven by SUMO (safe_rmm.sumo); not fusable
        from safe_rmm.sumo.backend import SumoWorld

        world = SumoWorld.spawn(layout, cfg, sp, int(drivers_ss.generate_state(1)[0]))
    else:
        stop_go = cast(StopGo | None, sp.stop_go)
        drivers = HdvDrivers(hdv, sp.behaviour, sp.v_des, stop_go, cfg.drivers)
        world = World(
            layout.road,
            cfg.vehicle,
            sp.state,
            sp.kind,
            sp.lane,
            drivers,
            cfg.env.substep,
            layout.road.lanes[0].width,
        )
    return world
