"""The control ticks of one decision period: the robust MPC-CBF (or any controller) -> vehicle.

Each tick (``env.control_period`` [s]) hands the controller what the CAVs know
(:func:`scene_now`: the percept and the planner's references), runs
:func:`~safe_rmm.control.closed_loop.tick` (controller -> truth model -> planner), then perceives
the new world (:mod:`safe_rmm.env.perception`). The step keeps a summary of its ticks
(:class:`TickStats`) for the rewards.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from safe_rmm.control.base import Controller, ControlResult, Scene
from safe_rmm.control.closed_loop import scene_of, tick
from safe_rmm.control.planner import Planner
from safe_rmm.env.perception import Percept, Perception
from safe_rmm.env.sections import EnvSections
from safe_rmm.sim.world import World


class LoopParts(NamedTuple):
    """The parts of one episode's closed loop below the policy (the environment's)."""

    cfg: EnvSections
    world: World
    controller: Controller
    planner: Planner
    perception: Perception


class TickStats(NamedTuple):
    """A decision period's ticks, per CAV (n_cav,): the share of ticks whose command was the
    controller's fallback, the sum of the speeds [m/s] over the ticks, the collision onsets."""

    fallback: np.ndarray
    speed_sum: np.ndarray
    hits: np.ndarray


class TickRun(NamedTuple):
    """The ticks' summary, the percept after the last tick, and the last tick's results (one
    per CAV; None when the period has no tick)."""

    stats: TickStats
    percept: Percept
    results: list[ControlResult] | None


def scene_now(parts: LoopParts, percept: Percept) -> Scene:
    """What the CAVs know now (``percept``), with the planner's references."""
    world, pc = parts.world, parts.cfg.planner
    return scene_of(
        world,
        percept.perceived,
        parts.planner.references(world),
        parts.cfg.vehicle,
        percept.reports if parts.controller.wants_lane_reports else None,
        parts.planner.intent.copy() if pc.coordinated else None,
        pc.intent_levels,
    )


def run_ticks(parts: LoopParts, percept: Percept) -> TickRun:
    """The control ticks of one decision period, from the percept at its start."""
    world, env_cfg = parts.world, parts.cfg.env
    n_cav, ticks = parts.cfg.scenario.n_cavs, env_cfg.ticks_per_decision
    fallback_ticks, speed_sum, hits = np.zeros(n_cav), np.zeros(n_cav), np.zeros(n_cav)
    results: list[ControlResult] | None = None
    for _ in range(ticks):
        results, collisions = tick(
            world,
            parts.controller,
            scene_now(parts, percept),
            env_cfg.control_period,
            parts.planner,
        )
        percept = parts.perception.perceive(world)
        if parts.cfg.planner.coordinated:
            note_refusals(parts.planner, results)
        fallback_ticks += [r.fallback for r in results]
        for c in collisions:
            for v in (c.i, c.j):
                if world.cav_pos[v] >= 0:
                    hits[world.cav_pos[v]] += 1
        speed_sum += world.state[world.cav_idx, 3]
    return TickRun(TickStats(fallback_ticks / ticks, speed_sum, hits), percept, results)


def note_refusals(planner: Planner, results: list[ControlResult]) -> None:
    """A refused *go* yields until the CAV's next decision (:meth:`Planner.refuse`)."""
    for k, r in enumerate(results):
        if r.info.get("intent") == "refused":
            planner.refuse(k)
