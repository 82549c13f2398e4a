"""Diverges (:mod:`safe_rmm.control.diverges`): which lanes leave one approach together, where
their centre lines are far enough apart, and that an ego follows a vehicle standing past the
split whose body its path would hit although the case (i) lane band lets it go."""

from __future__ import annotations

import numpy as np
import pytest

from safe_rmm.control.barrier_config import PRECEDING, BarrierConfig
from safe_rmm.control.diverges import STEP, _mark, diverge_table, lane_diverges
from safe_rmm.control.merges import MERGE_APART
from safe_rmm.control.neighbours import select
from safe_rmm.control.selection_inputs import EgoView, Seen, SelectContext
from safe_rmm.env.perception import lane_reports
from safe_rmm.sim.dynamics import VehicleConfig
from tests.control.conftest import crossing_world, highway_road, intersection_road
from tests.referee.checker import overlaps_shapely

STRAIGHT, LEFT = 0, 1  # the south arm's inner approach: straight on and the left turn
BODY = VehicleConfig()
EXACT = {"epsilon": (0.0, 0.0, 0.0, 0.0)}


def test_the_movements_of_one_approach_diverge_from_each_other():
    road = intersection_road()[0]
    pairs = {(lane, d.other) for lane in range(len(road.lanes)) for d in lane_diverges(road, lane)}
    assert (STRAIGHT, LEFT) in pairs and (LEFT, STRAIGHT) in pairs
    assert len(pairs) == len(road.lanes)  # each approach lane carries two movements
    assert all((b, a) in pairs for a, b in pairs)
    assert lane_diverges(highway_road(), 0) == ()  # parallel lanes share no start


@pytest.mark.parametrize("lane", range(16))
def test_past_apart_the_centre_lines_stay_merge_apart(lane):
    road = intersection_road()[0]
    for other, apart in lane_diverges(road, lane):
        ln = road.lanes[other]
        s = np.arange(apart, ln.cum_s[-1], STEP)
        _, d = road.lanes[lane].to_frenet(ln.position(s))
        assert np.all(np.abs(d) >= MERGE_APART)
        _, d_before = road.lanes[lane].to_frenet(ln.position(apart - STEP))
        assert abs(float(d_before)) < MERGE_APART  # the first such point, not a later one


def _stopped_ahead(s_straight: float) -> tuple:
    """CAV 0 standing on the straight lane at ``s_straight``, the ego (CAV 1) on the left turn
    at 81 m, 5 m/s; every CAV sees the truth."""
    world = crossing_world([STRAIGHT, LEFT], [s_straight, 81.0], [0.0, 5.0])
    truth = np.concatenate([world.state[:, :2], world.velocity()], axis=1)
    seen = Seen(truth, world.kind, {}, lane_reports(world))
    ego = EgoView(world.state[1], 1, LEFT, float(world.s[1]), float(world.d[1]), False)
    return world, ego, seen


def _marked(ego, seen, world, follow: bool) -> bool:
    cfg = BarrierConfig(**EXACT, diverge_follow=follow)
    sel = select(ego, seen, SelectContext(world.road, cfg, BODY))
    return any(nb.index == 0 and nb.case == PRECEDING for nb in sel.neighbours)


def _hit_on_the_way(world) -> bool:
    """Does the ego's body, driven along the left turn's centre line from where it is to 20 m
    further, touch CAV 0's body anywhere (shapely, not the project's geometry)?"""
    ln = world.road.lanes[LEFT]
    s = np.arange(float(world.s[1]), float(world.s[1]) + 20.0, 0.1)
    pose = np.repeat(world.state[None, :, :3], len(s), 0)
    pose[:, 1, :2], pose[:, 1, 2] = ln.position(s), [ln.heading(x) for x in s]
    return bool(overlaps_shapely(pose, world.length, world.width, 0, 1).any())


def test_an_ego_follows_a_vehicle_standing_past_the_split_in_its_path():
    for s_straight in (89.2, 89.6):  # the hole: about 88.9 to 89.9 m
        world, ego, seen = _stopped_ahead(s_straight)
        _, d = world.road.lanes[LEFT].to_frenet(world.state[0, :2])
        half = 0.5 * (world.road.lanes[LEFT].width + BODY.width)
        assert abs(float(d)) > half  # outside the case (i) lane band ...
        assert _hit_on_the_way(world)  # ... yet in the ego's path
        assert not _marked(ego, seen, world, follow=False)  # the hole without diverges
        assert _marked(ego, seen, world, follow=True)


def test_a_vehicle_past_apart_is_not_followed_and_not_in_the_path():
    world, ego, seen = _stopped_ahead(96.0)
    assert not _hit_on_the_way(world)
    assert not _marked(ego, seen, world, follow=True)


def test_without_reports_nothing_is_added():
    world, ego, seen = _stopped_ahead(89.6)
    blind = seen._replace(reports=None)
    assert _marked(ego, blind, world, follow=True) == _marked(ego, blind, world, follow=False)


def test_the_marking_kernel_equals_the_projections_it_stands_for():
    """``_mark`` against the same rule written with each lane's own projection
    (``Lane.to_frenet``), for random perceived positions around the intersection's approaches
    and random lane reports."""
    road = intersection_road()[0]
    rng = np.random.default_rng(11)
    radius, ahead = 2.0, 40.0
    marked = 0
    for lane in range(len(road.lanes)):
        table = diverge_table(road, lane)
        ego_s = float(rng.uniform(0.0, 90.0))
        ego_xy = road.lanes[lane].position(ego_s)
        xy = ego_xy + rng.uniform(-30.0, 30.0, (12, 2))
        reports = (rng.uniform(size=(12, len(road.lanes))) < 0.5).astype(float)
        free = rng.uniform(size=12) < 0.8
        want_case, want_free = np.full(12, -1), free.copy()
        for o, apart in table:
            s_o, _ = road.lanes[int(o)].to_frenet(xy)
            ds = road.lanes[lane].to_frenet(xy)[0] - ego_s
            near = want_free & (reports[:, int(o)] > 0) & (s_o - radius < apart)
            near &= (ds > 0.0) & (ds < ahead)
            want_case[near], want_free[near] = PRECEDING, False
        case = np.full(12, -1)
        packed = (road.pts, road.cum, road.offsets)
        _mark(xy, reports, free, table, (lane, ego_s), packed, (radius, ahead), case)
        assert np.array_equal(case, want_case) and np.array_equal(free, want_free)
        marked += int((case == PRECEDING).sum())
    assert marked > 0  # some vehicle was marked
