"""Case (iii) merges: the ego goes first only with a safe gap to a non-reacting HDV, else waits."""

from __future__ import annotations

import numpy as np
import pytest

from safe_rmm import make_env
from safe_rmm.baselines.scripted import KeepLaneMax
from safe_rmm.control.barrier_config import CROSSING, PRECEDING, BarrierConfig
from safe_rmm.control.merges import MERGE_APART, merge_gap_ok
from safe_rmm.control.neighbours import select
from safe_rmm.control.registry import make_controller
from safe_rmm.control.road_conflicts import lane_conflicts
from safe_rmm.control.selection_inputs import EgoView, Seen, SelectContext
from safe_rmm.eval.episode import run_episode
from safe_rmm.eval.metrics import select_from_world, true_min_barrier
from safe_rmm.sim.dynamics import VehicleConfig
from tests.control.conftest import ClosedLoop, intersection_road

CFG = BarrierConfig()
VC = VehicleConfig()


def test_gap_check_ego_far_ahead_or_follower_far_behind():
    # ego 5 m before the merge at 8 m/s; other 80 m before it at 10 m/s: plenty of time
    assert merge_gap_ok(-5.0, 8.0, 8.0, 20.0, 2.0, -80.0, 10.0, 7.0, 4.15, 4.0)
    # the same other 20 m before the merge catches the slow ego (the recorded collision)
    assert not merge_gap_ok(-5.0, 4.5, 4.5, 20.0, 2.0, -20.0, 16.0, 7.0, 4.15, 4.0)
    # a standing ego never goes first ahead of anything that arrives within the check
    assert not merge_gap_ok(-5.0, 0.0, 4.5, 20.0, 1e-3, -60.0, 10.0, 7.0, 4.15, 4.0)


def test_gap_check_is_monotone_in_the_follower_distance():
    ok = [
        merge_gap_ok(-5.0, 6.0, 6.0, 20.0, 2.0, -g, 12.0, 7.0, 4.15, 4.0)
        for g in np.linspace(0.0, 120.0, 61)
    ]
    first = ok.index(True)
    assert not any(ok[:first]) and all(ok[first:])


def test_wait_point_is_where_the_lanes_are_apart():
    road, _ = intersection_road()
    names = {ln.name: ln.id for ln in road.lanes}
    lane = names["S1-right"]
    ((other, s_e, _, wait),) = [c for c in lane_conflicts(road, lane) if c[3] == c[3]]
    assert road.lanes[other].name == "W1-straight" and wait < s_e
    _, d = road.lanes[other].to_frenet(road.lanes[lane].position(np.array([wait, wait + 0.5])))
    assert abs(d[0]) >= MERGE_APART > abs(d[1])


def _scene(runner_s, runner_v, kind_other=1, ego_s=70.0, ego_v=5.0):
    road, _ = intersection_road()
    names = {ln.name: ln.id for ln in road.lanes}
    ego_ln, run_ln = road.lanes[names["S1-right"]], road.lanes[names["W1-straight"]]
    xy = ego_ln.position(ego_s)
    ego = np.array([xy[0], xy[1], ego_ln.heading(ego_s), ego_v, 0.0, 0.0])
    h = float(run_ln.heading(runner_s))
    z = np.array(
        [
            [xy[0], xy[1], 0, 0],
            [*run_ln.position(runner_s), runner_v * np.cos(h), runner_v * np.sin(h)],
        ]
    )
    cfg0 = CFG.model_copy(update={"epsilon": (0.0,) * 4})
    return (
        select(
            EgoView(ego, 0, ego_ln.id, ego_s, 0.0, False),
            Seen(z, np.array([0, kind_other])),
            SelectContext(road, cfg0, VC),
        ),
        road,
        ego_ln,
    )


def test_ego_waits_for_a_close_fast_hdv():
    sel, road, ln = _scene(runner_s=75.0, runner_v=10.0)
    cases = [(n.index, n.case) for n in sel.neighbours]
    assert (-1, PRECEDING) in cases and (1, CROSSING) in cases
    stop = [n for n in sel.neighbours if n.virtual][0]
    s_stop, _ = ln.to_frenet(stop.z[None, :2])
    wait = [c[3] for c in lane_conflicts(road, ln.id) if c[3] == c[3]][0]
    assert s_stop[0] == pytest.approx(wait + CFG.preceding.a * CFG.preceding.v0, abs=1e-6)
    assert stop.exact


def test_ego_goes_first_ahead_of_a_far_hdv_and_never_waits_for_a_cav():
    sel, _, _ = _scene(runner_s=0.0, runner_v=8.0, ego_s=80.0, ego_v=6.0)
    assert not any(n.virtual for n in sel.neighbours)
    sel, _, _ = _scene(runner_s=75.0, runner_v=10.0, kind_other=0)
    assert not any(n.virtual for n in sel.neighbours)  # a CAV behind reacts (V2V priority)


def test_virtual_stop_is_not_a_vehicle_in_the_true_barrier():
    road, _ = intersection_road()
    names = {ln.name: ln.id for ln in road.lanes}
    loop = ClosedLoop(
        road, (names["S1-right"], 70.0, 5.0), [(names["W1-straight"], 75.0, 10.0, "runner")]
    )
    assert any(nb.virtual for nb in select_from_world(loop.world, 0, CFG).neighbours)
    b = true_min_barrier(loop.world, CFG)
    assert np.isfinite(b)  # the runner, not the virtual point (which sits 6 m + ahead)


def test_recorded_merge_rear_end_is_avoided():
    """ERR^V, seed 3261737604: CAV 0 turned right 13 m ahead of a red-light runner and was
    rear-ended at t = 5.22 s (before merges had their own rule). Now it waits."""
    env0 = make_env("intersection", noise="err_v")
    ctrl = make_controller("robust_mpc", env0.cfg)
    env = make_env("intersection", noise="err_v", controller=ctrl)
    rec = run_episode(env, KeepLaneMax(), 3261737604)
    assert rec.collision_events == 0, rec.collisions
