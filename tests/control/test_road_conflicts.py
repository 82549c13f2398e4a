"""The conflicts of each lane, cached per road (:mod:`safe_rmm.control.road_conflicts`): the
records are the road's conflict points seen from the lane (merges with their wait point,
crossings without), the table holds the same numbers as arrays, and each road has its own."""

from __future__ import annotations

import numpy as np
from conftest import intersection_road

from safe_rmm.control.merges import MERGE_APART, merge_wait
from safe_rmm.control.road_conflicts import conflict_table, lane_conflicts

ROAD, INDEX = intersection_road()
MERGE = next(c for c in ROAD.conflicts if c.kind == "merge")


def test_records_are_the_road_conflict_points_of_the_lane():
    for lane in range(len(ROAD.lanes)):
        got = lane_conflicts(ROAD, lane)
        points = [c for c in ROAD.conflicts if lane in (c.lane_a, c.lane_b)]
        assert len(got) == len(points)
        for c, p in zip(got, points, strict=True):
            mine, theirs = (p.s_a, p.s_b) if p.lane_a == lane else (p.s_b, p.s_a)
            assert (c.other, c.s_e, c.s_o) == (
                p.lane_b if p.lane_a == lane else p.lane_a,
                mine,
                theirs,
            )
            assert np.isnan(c.wait) == (p.kind == "cross")


def test_a_merge_waits_where_the_lanes_are_apart():
    c = next(c for c in lane_conflicts(ROAD, MERGE.lane_a) if c.other == MERGE.lane_b)
    assert c.wait == merge_wait(ROAD, MERGE.lane_a, MERGE.lane_b, MERGE.s_a) < MERGE.s_a
    _, d = ROAD.lanes[MERGE.lane_b].to_frenet(ROAD.lanes[MERGE.lane_a].position(np.array(c.wait)))
    assert abs(float(d)) >= MERGE_APART


def test_table_holds_the_records_as_arrays():
    lane = INDEX[("N", 1, "straight")]
    recs = lane_conflicts(ROAD, lane)
    other, s_e, s_o, lanes, widths = conflict_table(ROAD, lane)
    assert other.dtype == lanes.dtype == np.int64 and len(recs) > 0
    np.testing.assert_array_equal(other, [c.other for c in recs])
    np.testing.assert_array_equal(s_e, [c.s_e for c in recs])
    np.testing.assert_array_equal(s_o, [c.s_o for c in recs])
    np.testing.assert_array_equal(lanes, sorted({c.other for c in recs}))
    np.testing.assert_array_equal(widths, [ROAD.lanes[int(o)].width for o in lanes])


def test_cached_per_road_object():
    lane = INDEX[("N", 1, "straight")]
    first = lane_conflicts(ROAD, lane)
    assert lane_conflicts(ROAD, lane) is first and conflict_table(ROAD, lane) is conflict_table(
        ROAD, lane
    )
    other_road, _ = intersection_road()  # equal but another object: its own entry
    again = lane_conflicts(other_road, lane)
    assert again is not first
    assert [c[:3] for c in again] == [c[:3] for c in first]
