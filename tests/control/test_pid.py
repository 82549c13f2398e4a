"""PID tracking controller: speed step response, integral action, anti-windup, lateral tracking."""

from __future__ import annotations

import numpy as np
import pytest

import safe_rmm
from safe_rmm.control.actions import CHANGE_LANE_LEFT, CHANGE_LANE_RIGHT, KEEP_LANE_MAX
from safe_rmm.control.base import Reference, Scene
from safe_rmm.control.pid import PidConfig, PidController
from safe_rmm.scenarios.highway import HighwayConfig, build_road
from safe_rmm.sim.dynamics import VehicleConfig, truth_substep

VC = VehicleConfig()
ROAD = build_road(HighwayConfig(n_lanes=1))
TICK, SUB = 0.05, 0.01


def closed_loop(ctrl, v0: float, ref: Reference, seconds: float, bias=lambda t: 0.0):
    """One vehicle on a straight lane under ``ctrl``; ``bias(t)`` [m/s^2] is an unmodelled
    longitudinal disturbance (a grade) added to the truth. Returns times and speeds, (n,)."""
    state = np.zeros((1, 6))
    state[0, :2], state[0, 3] = ROAD.lanes[0].position(60.0), v0
    ctrl.reset(1)
    t, ts, vs = 0.0, [], []
    for _ in range(int(round(seconds / TICK))):
        s, d = ROAD.lanes[0].to_frenet(state[:, :2])
        x, y, psi, v = state[0, :4]
        seen = np.array([[[x, y, v * np.cos(psi), v * np.sin(psi)]]])
        scene = Scene(
            state.copy(),
            np.array([0]),
            np.array([0]),
            s,
            d,
            seen,
            np.array([0]),
            np.array([VC.length]),
            np.array([VC.width]),
            [ref],
            ROAD,
            t,
            VC,
        )
        u = ctrl.control(scene)[0].u
        for _ in range(int(round(TICK / SUB))):
            truth_substep(state, 0, u[0], u[1], VC.truth_params(), SUB)
            state[0, 3] = max(state[0, 3] + bias(t) * SUB, 0.0)
            t += SUB
        ts.append(t)
        vs.append(state[0, 3])
    return np.array(ts), np.array(vs)


def test_speed_step_settles_without_steady_state_error():
    ref = Reference(lane=0, a_ref=VC.a_max, v_ref=15.0)
    t, v = closed_loop(PidController(), 10.0, ref, 12.0, bias=lambda t: -0.8)
    assert abs(v[t > 10.0] - 15.0).max() < 0.05  # integral action removes the grade's offset
    assert abs(v[-1] - 15.0) < 0.02
    assert v.max() < 15.5  # little overshoot
    # negative control: P only leaves an offset of about bias / kp
    _, v_p = closed_loop(PidController(PidConfig(ki=0.0)), 10.0, ref, 12.0, bias=lambda t: -0.8)
    assert 15.0 - v_p[-1] > 0.3


def test_keep_lane_zero_throttle_holds_speed():
    ref = Reference(lane=0, a_ref=0.0, v_ref=20.0)
    _, v = closed_loop(PidController(), 12.0, ref, 5.0)
    assert abs(v - 12.0).max() < 0.05


def test_anti_windup_limits_overshoot_after_saturation():
    """Held back by a steep grade for 6 s, then released: without anti-windup the integrator
    has wound up and the speed overshoots the reference; with it, hardly at all."""
    ref = Reference(lane=0, a_ref=VC.a_max, v_ref=12.0)
    hill = lambda t: -6.0 if t < 6.0 else 0.0  # noqa: E731
    on, off = PidController(), PidController(PidConfig(anti_windup=False))
    t, v_on = closed_loop(on, 5.0, ref, 16.0, hill)
    _, v_off = closed_loop(off, 5.0, ref, 16.0, hill)
    after = t > 6.0
    assert v_on[after].max() - 12.0 < 0.3
    assert v_off[after].max() - 12.0 > 1.0
    assert abs(on.cfg.ki * on.integ[0]) <= on.cfg.integral_limit + 1e-9
    assert abs(v_on[-1] - 12.0) < 0.05


def test_applied_override_undoes_integration_and_reset_clears():
    ctrl = PidController()
    ref = Reference(lane=0, a_ref=VC.a_max, v_ref=20.0)
    closed_loop(ctrl, 10.0, ref, 0.5)
    before = ctrl.integ[0] - ctrl.step_inc[0]
    ctrl.applied(0, VC.a_min)  # a shield braked although the PID wanted to accelerate
    assert ctrl.integ[0] == pytest.approx(before)
    ctrl.reset(2)
    assert np.all(np.isnan(ctrl.v_target)) and np.all(ctrl.integ == 0.0)


def run_env(env, action_of, seconds: float):
    """Step ``env`` for ``seconds`` with ``action_of(step) -> action`` for every agent."""
    for step in range(int(round(seconds / env.decision_period))):
        env.step({a: action_of(step) for a in env.agents})


def single_cav_highway(**kw):
    env = safe_rmm.make_env(
        "highway", controller=PidController(), seed=1, n_cavs=1, n_hdvs=0, stop_go=False, **kw
    )
    env.reset(seed=1)
    return env


def test_env_speed_ramps_to_the_limit_and_settles():
    env = single_cav_highway()
    speeds = []
    for _ in range(50):
        env.step({"cav_0": KEEP_LANE_MAX})
        speeds.append(env.world.state[0, 3])
    assert max(speeds) < 20.3
    assert abs(np.array(speeds[-10:]) - 20.0).max() < 0.05


def test_lateral_tracking_converges_to_lane_centre():
    env = single_cav_highway()
    env.world.state[0, 1] += 1.2  # start 1.2 m left of the centre line
    env.world.update_geometry()
    run_env(env, lambda _: KEEP_LANE_MAX, 4.0)
    assert abs(env.world.d[0]) < 0.05
    assert abs(np.sin(env.world.state[0, 2] - env.world.lane_heading[0])) < 0.01


def test_lane_change_completes_on_the_highway():
    env = single_cav_highway(n_lanes=3)
    lane0 = int(env.world.lane[0])
    left = env.world.road.lanes[lane0].left >= 0
    act, target = (CHANGE_LANE_LEFT, lane0 + 1) if left else (CHANGE_LANE_RIGHT, lane0 - 1)
    run_env(env, lambda step: act if step == 0 else KEEP_LANE_MAX, 5.0)
    assert env.world.lane[0] == target
    assert abs(env.world.d[0]) < 0.1 and not env.planner.changing[0]
    assert not env.world.collisions
