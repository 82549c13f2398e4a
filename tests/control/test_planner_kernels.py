"""The planner's per-tick kernels (control.planner_kernels): the curve speed cap, the smoothstep
lane-change offset, lane-change completion and abort, and where a lane change may start."""

from __future__ import annotations

import numpy as np
import pytest

from safe_rmm.control.actions import CHANGE_LANE_LEFT, CHANGE_LANE_RIGHT, n_actions
from safe_rmm.control.lanes import lane_table
from safe_rmm.control.planner_kernels import (
    REF_HORIZON,
    action_masks,
    blend_offset,
    curve_speed,
    finish_lane_changes,
    speed_cap,
)
from tests.control.conftest import highway_road, intersection_road

A_LAT = 3.0


def _cap(road, lane: int, s: float) -> float:
    t = lane_table(road)
    return speed_cap(lane, s, A_LAT, t.speed_limit, t.kappa_s, t.kappa, t.kappa_off)


def test_speed_cap_is_the_limit_on_a_straight_lane():
    road = highway_road()
    for ln in road.lanes:
        assert _cap(road, ln.id, 50.0) == ln.speed_limit


def test_speed_cap_on_a_turn_is_the_curve_speed_below_the_limit():
    road, _ = intersection_road()
    turns = [ln for ln in road.lanes if len(ln.kappa) and ln.kappa.max() > 1e-3]
    assert turns
    for ln in turns:
        s = float(ln.cum_s[1 + int(np.argmax(ln.kappa))]) - 0.5 * REF_HORIZON
        want = curve_speed(ln, s, REF_HORIZON, A_LAT)
        assert want < ln.speed_limit  # the cap binds here
        assert _cap(road, ln.id, s) == pytest.approx(want, rel=1e-12)
        far = float(ln.cum_s[-1]) + 10.0  # past every vertex: no curvature ahead
        assert _cap(road, ln.id, far) == ln.speed_limit


def test_blend_offset_goes_smoothly_from_the_start_offset_to_the_centre():
    d0, s0, length = 3.5, 10.0, 20.0
    assert blend_offset(s0 - 5.0, d0, s0, length) == d0
    assert blend_offset(s0, d0, s0, length) == d0
    assert blend_offset(s0 + 0.5 * length, d0, s0, length) == pytest.approx(0.5 * d0)
    assert blend_offset(s0 + length, d0, s0, length) == 0.0
    assert blend_offset(s0 + 2 * length, d0, s0, length) == 0.0
    path = [blend_offset(s, d0, s0, length) for s in np.linspace(s0, s0 + length, 41)]
    assert np.all(np.diff(path) < 0)  # monotone toward the new centre line


def _changes(d, s, time):
    """Four CAVs (world indices 0..3) changing from lane 0 to lane 1 since t = 0 at s0 = 0 over
    20 m, but CAV 3, which is not changing."""
    n = 4
    state = {
        "changing": np.array([True, True, True, False]),
        "lc_t0": np.zeros(n),
        "lc_s0": np.zeros(n),
        "lc_len": np.full(n, 20.0),
        "lc_from": np.zeros(n, dtype=np.int64),
        "target_lane": np.ones(n, dtype=np.int64),
    }
    args = (
        state["changing"],
        state["lc_t0"],
        state["lc_s0"],
        state["lc_len"],
        state["lc_from"],
        np.arange(n, dtype=np.int64),
        state["target_lane"],
        np.asarray(s, dtype=float),
        np.asarray(d, dtype=float),
        time,
        0.3,  # done offset [m]
        4.0,  # time-out [s]
        3.0,  # stay offset [m]: lane width 3.5 less the start offset 0.5
    )
    return finish_lane_changes(*args), state


def test_changes_complete_at_the_centre_line_and_abort_when_timed_out_in_the_old_lane():
    # 0: at the new centre past half the path; 1: still in its old lane; 2: crossed, off centre
    reverted, st = _changes([0.1, 3.4, 1.0, 3.4], [15.0, 5.0, 12.0, 5.0], 4.0)
    assert reverted
    assert list(st["changing"]) == [False, False, False, False]
    assert list(st["target_lane"]) == [1, 0, 1, 1]  # only CAV 1 gets its old lane back
    # negative control: before the time-out only CAV 0 completes and nothing is given back
    reverted, st = _changes([0.1, 3.4, 1.0, 3.4], [15.0, 5.0, 12.0, 5.0], 3.9)
    assert not reverted
    assert list(st["changing"]) == [False, True, True, False]
    assert list(st["target_lane"]) == [1, 1, 1, 1]
    # at the centre line but short of half the path it is not done yet
    _, st = _changes([0.1, 0.1, 0.1, 0.1], [5.0, 5.0, 5.0, 5.0], 1.0)
    assert list(st["changing"]) == [True, True, True, False]


def test_a_lane_change_starts_only_centred_in_the_zone_with_none_under_way():
    # three lanes: lane 0 has a right neighbour only, lane 1 both; change zone 20..80 m
    left, right = np.array([-1, 0, 1]), np.array([1, 2, -1])
    lo, hi = np.full(3, 20.0), np.full(3, 80.0)
    lane = np.array([1, 1, 1, 1, 1, 0])
    s = np.array([50.0, 10.0, 50.0, 50.0, 50.0, 50.0])
    d = np.array([0.0, 0.0, 0.0, 0.0, 0.8, 0.0])
    changing = np.array([False, False, True, False, False, False])
    crashed = np.array([False, False, False, True, False, False])
    out = np.zeros((6, n_actions(5)), dtype=np.int8)
    action_masks(out, np.arange(6), lane, s, d, changing, crashed, left, right, lo, hi, 0.5)
    changes = out[:, [CHANGE_LANE_LEFT, CHANGE_LANE_RIGHT]].tolist()
    # free; outside the zone; changing; crashed; off centre; no left neighbour
    assert changes == [[1, 1], [0, 0], [0, 0], [0, 0], [0, 0], [0, 1]]
    others = np.delete(out, [CHANGE_LANE_LEFT, CHANGE_LANE_RIGHT], axis=1)
    assert np.all(others == 1)  # the throttle actions are always available
