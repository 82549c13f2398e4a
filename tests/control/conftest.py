"""Closed-loop helpers for controller tests: one CAV and a few other vehicles in the real World.

``ClosedLoop(...)`` builds a :class:`~safe_rmm.sim.world.World` (truth model with actuator lag
and physics substeps) on a straight highway or the default intersection, and steps it with a
controller through the environment's own control tick (:func:`safe_rmm.control.closed_loop.tick`;
perceived = truth + an optional error function, a fixed reference instead of the planner).
Property-based tests can draw the initial conditions and the error, then check
``loop.run(...)`` results (``min_true_b``, ``collisions``, ``fallbacks``).
"""

from __future__ import annotations

import copy
from collections.abc import Callable

import numpy as np
import pytest

import safe_rmm
from safe_rmm.baselines.scripted import SCRIPTED
from safe_rmm.control.barrier_config import BarrierConfig
from safe_rmm.control.base import CONTROL_TICK, Controller, Reference, Scene
from safe_rmm.control.closed_loop import scene_of, tick
from safe_rmm.env.perception import lane_reports
from safe_rmm.eval.metrics import true_min_barrier
from safe_rmm.scenarios import highway, intersection
from safe_rmm.sim.drivers import IDM, RUNNER, STOP_GO, DriverConfig, HdvDrivers, StopGo
from safe_rmm.sim.dynamics import VehicleConfig
from safe_rmm.sim.world import CAV, HDV, World

BEHAVIOURS = {"idm": IDM, "runner": RUNNER, "stop_go": STOP_GO}


def highway_road(n_lanes: int = 3):
    return highway.build_road(highway.HighwayConfig(n_lanes=n_lanes))


def intersection_road():
    return intersection.build_road(intersection.IntersectionConfig())


class ClosedLoop:
    """One CAV (world index 0) and others, controlled at 0.05 s ticks.

    Args:
        road: the road; ``ego`` = (lane, s, v) of the CAV; ``others``: list of
            (lane, s, v, behaviour) with behaviour in ``idm`` / ``runner`` / ``stop_go``.
        stop_go: script of the stop-and-go vehicle (t_brake, decel, v_stop, hold, reaccel).
        a_ref, v_ref: the CAV's reference; error: ``f(t, truth (n, 4)) -> error (n, 4)``.
    """

    def __init__(
        self,
        road,
        ego,
        others,
        a_ref: float = 3.924,
        v_ref: float = 20.0,
        stop_go=(1.0, 6.0, 0.5, 1.5, 2.0),
        error: Callable | None = None,
        vehicle: VehicleConfig | None = None,
    ) -> None:
        self.road, self.vehicle = road, vehicle or VehicleConfig()
        lanes = [ego[0]] + [o[0] for o in others]
        state = np.zeros((len(lanes), 6))
        for k, (ln, s, v) in enumerate([ego[:3]] + [o[:3] for o in others]):
            lane = road.lanes[ln]
            state[k, :2], state[k, 2], state[k, 3] = lane.position(s), lane.heading(s), v
        kind = np.array([CAV] + [HDV] * len(others))
        beh = np.array([BEHAVIOURS[o[3]] for o in others], dtype=np.int64)
        drivers = HdvDrivers(
            np.arange(1, len(lanes)),
            beh,
            np.array([o[2] for o in others]),
            StopGo(*stop_go),
            DriverConfig(),
        )
        self.world = World(
            road, self.vehicle, state, kind, np.array(lanes), drivers, 0.01, road.lanes[0].width
        )
        self.ref = Reference(int(ego[0]), a_ref, v_ref)
        self.error = error

    def scene(self) -> Scene:
        w = self.world
        truth = np.concatenate([w.state[:, :2], w.velocity()], axis=1)
        err = np.zeros_like(truth) if self.error is None else self.error(w.time, truth)
        err[0] = 0.0
        return scene_of(w, (truth + err)[None], [self.ref], self.vehicle, lane_reports(w))

    def run(
        self, controller: Controller, seconds: float, barrier: BarrierConfig | None = None
    ) -> dict:
        """Simulate; returns min true barrier, collisions, fallback count and statuses."""
        controller.reset(1)
        min_b, fallbacks, statuses = np.inf, 0, []
        for _ in range(int(round(seconds / CONTROL_TICK))):
            res = tick(self.world, controller, self.scene(), CONTROL_TICK)[0][0]
            fallbacks += res.fallback
            statuses.append(res.status)
            min_b = min(min_b, true_min_barrier(self.world, barrier))
        return {
            "min_true_b": min_b,
            "collisions": list(self.world.collisions),
            "fallbacks": fallbacks,
            "statuses": statuses,
        }


def crossing_world(lanes: list[int], s, v) -> World:
    """CAVs only, CAV ``k`` on road lane ``lanes[k]`` at arc length ``s[k]`` [m], centred, at
    speed ``v[k]`` [m/s] along the lane (the intersection of :func:`intersection_road`)."""
    road = intersection_road()[0]
    n = len(s)
    state = np.zeros((n, 6))
    for k in range(n):
        lane = road.lanes[lanes[k]]
        state[k, :2], state[k, 2], state[k, 3] = lane.position(s[k]), lane.heading(s[k]), v[k]
    drivers = HdvDrivers(
        np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), np.zeros(0), None, DriverConfig()
    )
    return World(
        road,
        VehicleConfig(),
        state,
        np.full(n, CAV),
        np.array(lanes[:n]),
        drivers,
        0.01,
        road.lanes[0].width,
    )


def crossing_scene(world: World, intent=None, levels: int = 2) -> Scene:
    """``world``'s scene with every CAV seeing the truth (no perception error), a centred
    reference at 15 m/s, the lane reports and the intent levels ``intent`` ((n_cav,) or None:
    the paper's action set)."""
    truth = np.concatenate([world.state[:, :2], world.velocity()], axis=1)
    idx = world.cav_idx
    refs = [Reference(int(world.lane[i]), 3.924, 15.0) for i in idx]
    others = np.repeat(truth[None], len(idx), 0)
    intent = None if intent is None else np.asarray(intent)
    return scene_of(world, others, refs, VehicleConfig(), lane_reports(world), intent, levels)


@pytest.fixture
def closed_loop():
    """Factory fixture: ``closed_loop(road, ego, others, **kw) -> ClosedLoop``."""
    return ClosedLoop


def recorded_solves(ctrl, scenario: str, seed: int, episode_time: float = 4.0) -> list:
    """(problem before solving, status) of every QP that ``ctrl`` (a robust MPC) solves in a
    short closed-loop episode of ``scenario`` (rand noise, random actions, seed ``seed``)."""
    out, inner = [], ctrl.solve

    def solve(k, pd):
        before = copy.deepcopy(pd)
        status, us, extra = inner(k, pd)
        out.append((before, status))
        return status, us, extra

    ctrl.solve = solve
    env = safe_rmm.make_env(
        scenario, controller=ctrl, noise="rand", seed=seed, episode_time=episode_time
    )
    policy = SCRIPTED["random"]()
    policy.reset(seed)
    obs, _ = env.reset(seed=seed)
    while env.agents:
        obs, *_ = env.step(policy.act(obs))
    return out
