"""CBF shield (MCP low level): conflicts where PID alone collides, infeasibility, action masking
(its QP, rows and parameters: test_shield_qp.py, test_shield_rows.py, test_shield_config.py)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import safe_rmm
from safe_rmm.control.actions import CHANGE_LANE_LEFT, CHANGE_LANE_RIGHT
from safe_rmm.control.base import Scene
from safe_rmm.control.pid import PidController
from safe_rmm.control.shield import CbfShield
from safe_rmm.control.shield_config import ShieldConfig
from safe_rmm.control.shielded_pid import ShieldedPid
from safe_rmm.robustness import PERCEPTION_BOUND

ROBUST = ShieldConfig(robust=True)
# highway, one lane: a CAV at 15 m/s behind a vehicle at 15 m/s that brakes hard to a stop at 1 s
HARD_BRAKE = dict(
    n_lanes=1,
    n_cavs=1,
    n_hdvs=1,
    cav_speed_range=[15, 15],
    hdv_speed_range=[15, 15],
    hdv_spawn_range=[45, 50],
    stop_go_time_range=[1, 1],
)
# intersection: one CAV going straight, one red-light runner timed to meet it at the conflict
RUNNER = dict(n_cavs=1, n_hdvs=1, cav_moves=["straight"], conflict_jitter=0.0)


def cav_collisions(scenario: str, controller, seed: int, noise: str = "none", **kw) -> int:
    """Collision onsets involving a CAV in one ``KEEP_LANE_MAX`` episode."""
    env = safe_rmm.make_env(scenario, controller=controller, seed=seed, noise=noise, **kw)
    env.reset(seed=seed)
    while env.agents:
        env.step({a: 0 for a in env.agents})
    cav = set(env.world.cav_idx.tolist())
    return sum(c.i in cav or c.j in cav for c in env.world.collisions)


@pytest.mark.parametrize(
    ("scenario", "kw", "seed"), [("highway", HARD_BRAKE, 0), ("intersection", RUNNER, 0)]
)
def test_pid_alone_collides_and_the_shield_prevents_it(scenario, kw, seed):
    assert cav_collisions(scenario, PidController(), seed, **kw) >= 1  # the conflict is real
    assert cav_collisions(scenario, ShieldedPid(), seed, **kw) == 0


@pytest.mark.parametrize(
    ("scenario", "kw", "seed", "noise"),
    [
        ("highway", HARD_BRAKE, 0, "rand"),
        ("highway", HARD_BRAKE, 1, "err_v"),
        ("intersection", RUNNER, 1, "rand"),
        ("intersection", RUNNER, 2, "err_v"),
    ],
)
def test_robust_shield_prevents_collisions_under_noise(scenario, kw, seed, noise):
    assert cav_collisions(scenario, PidController(), seed, noise, **kw) >= 1
    assert cav_collisions(scenario, ShieldedPid(ROBUST), seed, noise, **kw) == 0


def scene_of(env, edits: dict[int, dict[str, float]]) -> Scene:
    """The scene after editing true states (vehicle -> {"s": .., "d": .., "v": ..}), no noise."""
    w = env.world
    for i, e in edits.items():
        lane = w.road.lanes[w.lane[i]]
        s, d = e.get("s", w.s[i]), e.get("d", 0.0)
        w.state[i, :2], w.state[i, 2] = lane.position(s, d), lane.heading(s)
        w.state[i, 3], w.state[i, 4:] = e.get("v", w.state[i, 3]), 0.0
    w.update_geometry()
    v, psi = w.state[:, 3], w.state[:, 2]
    truth = np.stack([w.state[:, 0], w.state[:, 1], v * np.cos(psi), v * np.sin(psi)], axis=1)
    idx = w.cav_idx
    return Scene(
        w.state[idx].copy(),
        idx,
        w.lane[idx].copy(),
        w.s[idx].copy(),
        w.d[idx].copy(),
        np.repeat(truth[None], len(idx), axis=0),
        w.kind,
        w.length,
        w.width,
        env.planner.references(w),
        w.road,
        w.time,
        env.cfg.vehicle,
    )


def hard_brake_env(**kw):
    env = safe_rmm.make_env("highway", seed=0, **{**HARD_BRAKE, "stop_go": False, **kw})
    env.reset(seed=0)
    return env


def test_certify_is_identity_when_safe_and_fails_when_infeasible():
    env = hard_brake_env()
    shield = CbfShield()
    far = scene_of(env, {0: {"s": 60.0, "v": 15.0}, 1: {"s": 160.0, "v": 15.0}})
    u, ok = shield.certify(far, 0, (1.0, 0.01))
    assert ok and np.allclose(u, (1.0, 0.01), atol=1e-4) and not shield.last["engaged"]
    near = scene_of(env, {0: {"s": 60.0, "v": 12.0}, 1: {"s": 80.0, "v": 12.0}})
    u, ok = shield.certify(near, 0, (3.0, 0.0))
    assert ok and u[0] < 3.0 - 0.1 and shield.last["engaged"]  # brakes less than possible
    wall = scene_of(env, {0: {"s": 60.0, "v": 15.0}, 1: {"s": 68.0, "v": 0.0}})
    u, ok = shield.certify(wall, 0, (1.0, 0.0))
    assert not ok and "infeasible" in shield.last["status"]
    res = ShieldedPid().control(wall)[0]  # the fallback: maximum braking in lane
    assert res.fallback and res.status == "infeasible" and res.u[0] == env.cfg.vehicle.a_min


def test_mask_removes_lane_changes_whose_qp_is_infeasible():
    env = hard_brake_env(n_lanes=2, n_cavs=1, cav_spawn_range=[5, 5])
    ctrl = ShieldedPid()
    ego_lane = int(env.world.lane[0])
    change = CHANGE_LANE_LEFT if ego_lane == 0 else CHANGE_LANE_RIGHT
    other = 1 - ego_lane
    env.world.lane[1] = other
    beside = scene_of(env, {0: {"s": 60.0, "v": 12.0}, 1: {"s": 62.0, "v": 12.0}})
    base = env.planner.mask(env.world, 0)
    assert base[change] == 1
    mask = ctrl.action_mask(beside, 0, base)
    assert mask[change] == 0 and mask[0] == 1 and mask.sum() == base.sum() - 1
    clear = scene_of(env, {1: {"s": 150.0}})
    assert np.array_equal(ctrl.action_mask(clear, 0, base), base)
    # a wall ahead in the own lane: keep-lane and the change (still in this lane) are both
    # infeasible; the lane-keeping actions stay (the fallback brakes in lane), the change goes
    env.world.lane[1] = ego_lane
    wall = scene_of(env, {0: {"s": 60.0, "v": 15.0}, 1: {"s": 68.0, "v": 0.0}})
    assert not ctrl.shield.feasible(wall, 0, ego_lane)
    mask = ctrl.action_mask(wall, 0, base)
    assert mask[change] == 0 and mask.sum() == base.sum() - 1


@settings(max_examples=40, deadline=None)
@given(
    gap=st.floats(12.0, 60.0),
    v=st.floats(0.0, 20.0),
    v_f=st.floats(0.0, 20.0),
    a_cmd=st.floats(-5.8, 3.9),
    w=st.tuples(*[st.floats(-1.0, 1.0)] * 4),
)
def test_robust_command_keeps_the_barrier_condition_at_the_true_state(gap, v, v_f, a_cmd, w):
    """docs/algorithm-notes.md §5.4: when the robust QP succeeds on the perceived state, its command
    satisfies the (non-robust) barrier condition at the true state, for any error in the box."""
    env = hard_brake_env()
    truth = scene_of(env, {0: {"s": 60.0, "v": v}, 1: {"s": 60.0 + gap, "v": v_f}})
    seen = scene_of(env, {})
    seen.others = truth.others.copy()
    seen.others[0, 1] += np.asarray(w) * PERCEPTION_BOUND
    robust, nominal = CbfShield(ROBUST), CbfShield()
    u, ok = robust.certify(seen, 0, (a_cmd, 0.0))
    if not ok:
        return
    for row in nominal.rows(truth, 0, int(truth.ego_lane[0])):
        if np.isfinite(row.zeta_max):
            assert row.g_a * u[0] + row.g_phi * u[1] >= row.rhs - row.zeta_max - 1e-3


def test_negative_control_nominal_shield_violates_the_true_barrier_under_noise():
    """The lead is perceived 5.5 m farther and 5.5 m/s faster than it is: the nominal shield
    lets the CAV accelerate and breaks the true barrier condition; the robust one does not."""
    env = hard_brake_env()
    truth = scene_of(env, {0: {"s": 60.0, "v": 15.0}, 1: {"s": 85.0, "v": 10.0}})
    seen = scene_of(env, {})
    seen.others = truth.others.copy()
    seen.others[0, 1] += np.array([1.0, 0.0, 1.0, 0.0]) * PERCEPTION_BOUND
    row = CbfShield().rows(truth, 0, 0)[0]
    g_a, rhs, z_max = row.g_a, row.rhs, row.zeta_max
    (a_nom, _), ok_nom = CbfShield().certify(seen, 0, (3.9, 0.0))
    (a_rob, _), ok_rob = CbfShield(ROBUST).certify(seen, 0, (3.9, 0.0))
    assert ok_nom and g_a * a_nom < rhs - z_max - 1.0
    assert ok_rob and g_a * a_rob >= rhs - z_max - 1e-3
