"""The closed loop below the policy: planner -> controller -> vehicle, one control tick at a time.

The block diagram of one decision period (the environment's step, :mod:`safe_rmm.env.cav_env`):

    plan_step(world, planner, actions)     # z(x, a): references; a lane change re-targets
    for each control tick:
        scene = ...                         # perception (safe_rmm.env.perception) + references
        tick(world, controller, scene, dt, planner)   # controller -> truth model -> planner

:func:`tick` is the one control tick and :func:`scene_of` the one way to say what the CAVs know
at it: the environment and the tests' closed loop call both. The
planner never writes the world; :func:`follow_targets` is where the vehicles take the planner's
target lanes as the lanes they drive in.

Fast path (opt-in, ``CavEnv(..., fused=True)``; :mod:`safe_rmm.control.fused`): for a
controller that offers a :class:`~safe_rmm.control.base.FastLaw` (stateless, per CAV, blind to the
other vehicles: lane keeping) and HDVs without MOBIL, ``run_decision`` runs every tick of a
decision period in one numba call:

    refs  = plan(...)                     # z(x_i, a_i): speed cap and lane-change offset
    u_cav = law(ego, refs)                # e.g. lane keeping, same function as control()
    u_hdv = hdv_kernel(...)               # IDM / runners / stop-and-go (no MOBIL)
    tick(state, u, ...)                   # truth model, substeps, collisions, geometry
    finish_lane_changes(...)              # planner book-keeping; the vehicles follow

with the same kernels in the same order as :func:`tick`, so both give the same numbers bit for
bit (tests/env/test_fast_path.py). Nothing is skipped: physics still runs every substep with a
collision check after each.
"""

from __future__ import annotations

import numpy as np

from safe_rmm.control.base import Controller, ControlResult, Reference, Scene
from safe_rmm.control.planner import Planner
from safe_rmm.sim.dynamics import VehicleConfig
from safe_rmm.sim.world import Collision, World


def follow_targets(world: World, planner: Planner) -> None:
    """The CAVs drive in their planner's target lanes from now on (Frenet frame and lane
    corridor follow at once)."""
    world.set_lanes(world.cav_idx, planner.target_lane)


def plan_step(world: World, planner: Planner, actions) -> bool:
    """The planner step of a decision: each CAV's action (``actions`` (n_cav,) ints) sets its
    reference; a lane change re-targets its lane, which the vehicle follows at once. Returns
    whether any lane change started (the lane reports change with it)."""
    started = planner.decide(world, actions)
    if not started.any():
        return False
    follow_targets(world, planner)
    planner.start_changes(world, started)
    return True


def scene_of(
    world: World,
    others: np.ndarray,
    refs: list[Reference],
    vehicle: VehicleConfig,
    lane_reports: np.ndarray | None = None,
    intent: np.ndarray | None = None,
    intent_levels: int = 2,
) -> Scene:
    """What ``world``'s CAVs know now: their exact own states and Frenet values, ``others``
    (n_cav, n, 4) the perceived (x, y, vx, vy) of every vehicle as each CAV sees it, the
    references ``refs`` (one per CAV) and the optional V2V/V2I channels (see :class:`Scene`)."""
    idx = world.cav_idx
    return Scene(
        world.state[idx],
        idx,
        world.lane[idx],
        world.s[idx],
        world.d[idx],
        others,
        world.kind,
        world.length,
        world.width,
        refs,
        world.road,
        world.time,
        vehicle,
        lane_reports,
        intent,
        intent_levels,
    )


def tick(
    world: World,
    controller: Controller,
    scene: Scene,
    period: float,
    planner: Planner | None = None,
) -> tuple[list[ControlResult], list[Collision]]:
    """One control tick: the controller's commands from ``scene`` (what the CAVs know now), the
    truth model for ``period`` [s] (HDV drivers, physics substeps, collisions), then the
    ``planner``'s lane-change book-keeping (finished and aborted changes; the vehicles follow an
    aborted change back). Returns the controller's results (one per CAV) and the collision
    onsets."""
    results = controller.control(scene)
    collisions = world.step(np.array([r.u for r in results]), period)
    if planner is not None and planner.update(world):
        follow_targets(world, planner)
    return results, collisions
