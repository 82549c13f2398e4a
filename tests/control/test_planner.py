"""The planner's lane-change book-keeping: completion, and the abort of a change that timed out
short of the new lane (the CAV gets its old lane back instead of steering for a lane it cannot
enter while it stays reported on it)."""

from __future__ import annotations

import numpy as np

import safe_rmm
from safe_rmm.control.actions import CHANGE_LANE_LEFT, CHANGE_LANE_RIGHT, KEEP_LANE_MAX
from safe_rmm.control.closed_loop import plan_step
from safe_rmm.control.registry import make_controller


def _change(timeout: float, seconds: float, seed: int = 3):
    """Highway episode under the robust MPC: CAV 0 asks for a lane change at once, then keeps
    its lane for ``seconds``; returns (env, lane before, target lane, per step the lane,
    offset [m] and changing flag of CAV 0)."""
    plain = safe_rmm.make_env("highway", planner={"lc_timeout": timeout})
    env = safe_rmm.make_env(
        "highway",
        seed=seed,
        planner={"lc_timeout": timeout},
        controller=make_controller("robust_mpc", plain.cfg),
    )
    obs, _ = env.reset()
    env.check_masks = False  # the change is asked for even where the controller's mask says no
    w, i = env.world, env.world.cav_idx[0]
    mask = env.planner.mask(w, 0)  # the planner's own: the controller's would refuse a held one
    act = CHANGE_LANE_LEFT if mask[CHANGE_LANE_LEFT] else CHANGE_LANE_RIGHT
    assert mask[act]
    start = int(w.lane[i])
    road_lane = w.road.lanes[start]
    target = road_lane.left if act == CHANGE_LANE_LEFT else road_lane.right
    lanes = []
    for step in range(int(round(seconds / env.decision_period))):
        acts = {a: KEEP_LANE_MAX for a in env.agents}
        if step == 0:
            acts["cav_0"] = act
        env.step(acts)
        lanes.append((int(w.lane[i]), float(w.d[i]), bool(env.planner.changing[0])))
    return env, start, target, lanes


def test_a_change_held_until_its_time_out_is_aborted():
    # seed 3: the target lane is not safe, the controller holds the change for its whole 4 s;
    # then it is given up and the CAV is back on its lane (before this, it stayed on the
    # target lane, a lane width off its centre line, for the rest of the episode)
    env, start, target, lanes = _change(4.0, 6.0, seed=3)
    assert all(ln == target and changing for ln, _, changing in lanes[:19])
    lane, d, changing = lanes[-1]
    assert lane == start and not changing and abs(d) < 0.5


def test_a_change_that_started_late_completes_after_its_time_out():
    # seed 5: held for 3.4 s, then under way when the 4 s run out: it must complete, not be
    # handed back to the old lane mid-manoeuvre
    env, start, target, lanes = _change(4.0, 8.0, seed=5)
    assert not env.world.crashed.any()
    lane, d, changing = lanes[-1]
    assert lane == target and not changing and abs(d) < 0.5
    assert all(ln == target for ln, _, _ in lanes)


def test_a_change_that_times_out_short_of_the_new_lane_is_aborted():
    # 0.4 s is far too short to cross half a lane: the change must be given up and the CAV
    # handed back its own lane, centred near it (not still offset by a lane width)
    env, start, target, lanes = _change(0.4, 2.0)
    assert lanes[0][0] == target and lanes[0][2]
    lane, d, changing = lanes[-1]
    assert lane == start and not changing
    assert abs(d) < 0.5 * env.world.lane_width
    # and a new change may start again once it is back near the centre line
    assert env.planner.lc_from[0] == start


def test_a_change_that_crossed_keeps_the_new_lane():
    # seed 4: the target lane is free, the change completes before its time-out
    env, start, target, lanes = _change(4.0, 6.0, seed=4)
    assert not env.world.crashed.any()
    lane, d, changing = lanes[-1]
    assert lane == target and not changing and abs(d) < 0.5
    assert all(ln == target for ln, _, _ in lanes)  # never handed back


def test_an_abort_recomputes_the_geometry():
    # right after the abort the world's Frenet values are those of the lane it is now on
    env, start, _, lanes = _change(0.4, 1.0)
    w = env.world
    assert lanes[-1][0] == start
    s, d, leader = w.s.copy(), w.d.copy(), w.leader.copy()
    w.update_geometry()
    assert np.array_equal(s, w.s) and np.array_equal(d, w.d) and np.array_equal(leader, w.leader)


def test_the_planner_keeps_its_target_lane_and_never_writes_the_world():
    # decide() re-targets the CAV's lane in the planner only; plan_step() is where the vehicle
    # follows it (World.lane, with the Frenet values of the new lane at once)
    env = safe_rmm.make_env("highway", seed=4)
    env.reset()
    w, planner, i = env.world, env.planner, env.world.cav_idx[0]
    mask = planner.mask(w, 0)
    act = CHANGE_LANE_LEFT if mask[CHANGE_LANE_LEFT] else CHANGE_LANE_RIGHT
    assert mask[act]
    start = int(w.lane[i])
    lane, d, s = w.lane.copy(), w.d.copy(), w.s.copy()
    actions = [KEEP_LANE_MAX] * len(env.possible_agents)
    actions[0] = act
    started = planner.decide(w, actions)
    assert started[0] and not started[1:].any()
    assert np.array_equal(w.lane, lane) and np.array_equal(w.d, d) and np.array_equal(w.s, s)
    assert planner.target_lane[0] != start and planner.lc_from[0] == start
    planner2 = env.planner.__class__(env.cfg.planner, env.cfg.vehicle.a_max, lane[w.cav_idx])
    assert plan_step(w, planner2, actions)
    assert w.lane[i] == planner2.target_lane[0] != start
    assert abs(abs(w.d[i]) - w.lane_width) < 0.5  # now a lane width off its new centre line
    assert planner2.lc_d0[0] == w.d[i] and planner2.lc_s0[0] == w.s[i]
