"""Lanes (Frenet conversion), the packed-road kernels, conflict points and lane neighbours."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numba import njit
from scipy.spatial import cKDTree

from safe_rmm.scenarios.highway import HighwayConfig
from safe_rmm.scenarios.highway import build_road as build_highway
from safe_rmm.scenarios.intersection import ARMS, IntersectionConfig
from safe_rmm.scenarios.intersection import build_road as build_intersection
from safe_rmm.sim.road import (
    Lane,
    Road,
    find_conflicts,
    lane_point,
    project_on_lanes,
    project_points,
)


def straight_lane(heading: float = 0.3, length: float = 100.0) -> Lane:
    start = np.array([5.0, -3.0])
    end = start + length * np.array([np.cos(heading), np.sin(heading)])
    return Lane(0, np.array([start, start + 0.4 * (end - start), end]), 3.5, 15.0)


def arc_lane(
    radius: float = 20.0,
    sweep: float = np.pi / 2,
    step: float = 1.0,
    lead: float = 30.0,
    left: bool = True,
) -> tuple[Lane, np.ndarray]:
    """Straight approach along +x to the origin, then an arc of ``radius`` turning left
    (centre (0, R)) or right (centre (0, -R)), then a straight exit. Returns the lane and
    the arc centre."""
    sign = 1.0 if left else -1.0
    centre = np.array([0.0, sign * radius])
    n = int(np.ceil(sweep * radius / step))
    ang = -sign * np.pi / 2 + sign * np.linspace(0.0, sweep, n + 1)
    arc = centre + radius * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    exit_dir = np.array([np.cos(sign * sweep), np.sin(sign * sweep)])
    pts = np.vstack([[[-lead, 0.0]], arc, [arc[-1] + 30.0 * exit_dir]])
    return Lane(0, pts, 3.5, 15.0), centre


# ------------------------------------------------------------------------- straight lanes
def test_straight_lane_length_and_heading():
    lane = straight_lane(0.3)
    assert lane.length == pytest.approx(100.0)
    np.testing.assert_allclose(lane.heading(np.array([0.0, 50.0, 99.0])), 0.3)


@settings(max_examples=200, deadline=None)
@given(st.floats(0.0, 100.0), st.floats(-5.0, 5.0), st.floats(-np.pi, np.pi))
def test_straight_round_trip(s, d, heading):
    lane = straight_lane(heading)
    xy = lane.position(s, d)
    s2, d2 = lane.to_frenet(xy)
    assert float(s2) == pytest.approx(s, abs=1e-9)
    assert float(d2) == pytest.approx(d, abs=1e-9)
    # and the point is where it should be, computed by hand
    t = np.array([np.cos(heading), np.sin(heading)])
    n = np.array([-t[1], t[0]])
    np.testing.assert_allclose(xy, lane.points[0] + s * t + d * n, atol=1e-9)


def test_d_positive_to_the_left():
    # lane driving +y: its left is -x
    lane = Lane(0, np.array([[0.0, 0.0], [0.0, 50.0]]), 3.5, 15.0)
    np.testing.assert_allclose(lane.position(10.0, 2.0), [-2.0, 10.0])
    s, d = lane.to_frenet(np.array([[1.5, 20.0], [-1.5, 20.0]]))
    np.testing.assert_allclose(s, [20.0, 20.0])
    np.testing.assert_allclose(d, [-1.5, 1.5])


def test_frenet_batched_shapes():
    lane = straight_lane()
    s = np.linspace(0, 90, 12).reshape(3, 4)
    xy = lane.position(s, 0.5)
    assert xy.shape == (3, 4, 2)
    s2, d2 = lane.to_frenet(xy)
    assert s2.shape == d2.shape == (3, 4)
    np.testing.assert_allclose(s2, s, atol=1e-9)
    np.testing.assert_allclose(d2, 0.5, atol=1e-9)


def test_beyond_the_ends_extrapolates():
    """Before the start and past the end, s continues linearly (negative, > length)."""
    lane = straight_lane(0.0)
    for s in (-7.0, 108.0):
        s2, d2 = lane.to_frenet(lane.position(s, 1.0))
        assert float(s2) == pytest.approx(s)
        assert float(d2) == pytest.approx(1.0)


# ---------------------------------------------------------------------------- curved lanes
@pytest.mark.parametrize("left", [True, False])
def test_arc_round_trip_on_the_polyline(left):
    lane, _ = arc_lane(left=left)
    rng = np.random.default_rng(1)
    s = rng.uniform(0.0, lane.length, 400)
    d = rng.uniform(-1.75, 1.75, 400)
    xy = lane.position(s, d)
    s2, d2 = lane.to_frenet(xy)
    # position(to_frenet(p)) == p exactly for any nearby point
    np.testing.assert_allclose(lane.position(s2, d2), xy, atol=1e-9)
    # (s, d) come back up to the polyline's corner ambiguity, |d| * (turn angle per vertex)
    turn = np.abs(np.diff(np.unwrap(np.arctan2(*np.diff(lane.points, axis=0).T[::-1])))).max()
    np.testing.assert_allclose(s2, s, atol=1.75 * turn + 1e-9)
    np.testing.assert_allclose(d2, d, atol=1.75 * turn**2 + 1e-9)
    # at segment midpoints the nearest segment is unambiguous: exact round trip
    mid = 0.5 * (lane.cum_s[1:] + lane.cum_s[:-1])
    s3, d3 = lane.to_frenet(lane.position(mid, 1.2))
    np.testing.assert_allclose(s3, mid, atol=1e-9)
    np.testing.assert_allclose(d3, 1.2, atol=1e-9)


@pytest.mark.parametrize("left", [True, False])
def test_arc_frenet_matches_true_circle(left):
    """On the arc, d is the radial offset toward the centre for a left turn (away from it for a
    right turn) and s grows with the swept angle, up to the chord approximation."""
    radius, step, lead = 20.0, 1.0, 30.0
    lane, centre = arc_lane(radius=radius, step=step, lead=lead, left=left)
    sign = 1.0 if left else -1.0
    theta = np.linspace(0.05, np.pi / 2 - 0.05, 50)  # swept angle
    for d in (-1.5, 0.0, 1.5):
        r = radius - sign * d
        pts = centre + r * np.stack([np.sin(theta), -sign * np.cos(theta)], axis=1)
        s, dd = lane.to_frenet(pts)
        dtheta = (np.pi / 2) / (len(lane.points) - 3)  # angle per chord
        sag = max(r, radius) * (1 - np.cos(dtheta / 2))  # chord-to-arc distance
        np.testing.assert_allclose(dd, d, atol=sag + 1e-9)
        # s: chord shortfall accumulated along the arc, plus the foot shift |d| sin(dtheta / 2)
        shortfall = radius * theta * (1 - np.sinc(dtheta / 2 / np.pi))
        np.testing.assert_allclose(
            s, lead + radius * theta, atol=float(shortfall.max() + abs(d) * dtheta / 2 + 1e-9)
        )
    # the lane length is the polyline length: lead + chords + exit
    n_seg = len(lane.points) - 3
    chord = 2 * radius * np.sin(np.pi / 4 / n_seg)
    assert lane.length == pytest.approx(lead + n_seg * chord + 30.0)


def test_curvature_of_arc():
    lane, _ = arc_lane(radius=20.0)
    assert lane.max_curvature(35.0, 55.0) == pytest.approx(1 / 20.0, rel=0.01)
    assert lane.max_curvature(0.0, 25.0) == 0.0  # straight approach
    assert lane.max_curvature(lane.length - 20.0, lane.length) == 0.0


# --------------------------------------------------------------- packed kernels vs Lane
@pytest.fixture(scope="module")
def inter():
    cfg = IntersectionConfig()
    road, index = build_intersection(cfg)
    return cfg, road, index


def test_packed_kernels_agree_with_lane_methods(inter):
    _, road, _ = inter
    rng = np.random.default_rng(2)
    for lane in road.lanes:
        s = rng.uniform(-2.0, lane.length + 2.0, 30)
        d = rng.uniform(-1.5, 1.5, 30)
        xy = lane.position(s, d)
        for k in range(len(s)):
            x, y, h = lane_point(lane.id, s[k], d[k], road.pts, road.cum, road.offsets)
            np.testing.assert_allclose([x, y], xy[k], atol=1e-9)
            assert h == pytest.approx(float(lane.heading(s[k])))
        ps, pd, _ = project_on_lanes(xy, np.full(len(s), lane.id), road.pts, road.cum, road.offsets)
        ls, ld = lane.to_frenet(xy)
        np.testing.assert_allclose(ps, ls, atol=1e-9)
        np.testing.assert_allclose(pd, ld, atol=1e-9)


# -------------------------------------------------------------------------- conflicts
def test_conflict_points_lie_on_both_lanes(inter):
    _, road, _ = inter
    assert len(road.conflicts) > 0
    for c in road.conflicts:
        a, b = road.lanes[c.lane_a], road.lanes[c.lane_b]
        pa, pb = a.position(c.s_a), b.position(c.s_b)
        np.testing.assert_allclose(pa, c.xy, atol=1e-6)
        # crossings are exact; a merge is where the lanes come within the 0.3 m tolerance
        tol = 1e-6 if c.kind == "cross" else 0.3 + 1e-6
        assert np.linalg.norm(pa - pb) <= tol, (a.name, b.name, c.kind)
        assert c.kind in ("cross", "merge")
        assert 0.0 <= c.s_a <= a.length and 0.0 <= c.s_b <= b.length


def test_conflicts_of_is_symmetric(inter):
    _, road, _ = inter
    for c in road.conflicts:
        assert (c.lane_b, c.s_a, c.s_b) in road.conflicts_of(c.lane_a)
        assert (c.lane_a, c.s_b, c.s_a) in road.conflicts_of(c.lane_b)
    total = sum(len(road.conflicts_of(ln.id)) for ln in road.lanes)
    assert total == 2 * len(road.conflicts)


def test_straight_crossings_closed_form(inter):
    """S lane i (x = w (i + 1/2), driving +y) crosses E lane j (y = w (j + 1/2), driving -x)
    at s_S = arm + h + y_j and s_E = arm + h - x_i."""
    cfg, road, index = inter
    h, w = cfg.half_box, cfg.lane_width
    for i, j in itertools.product(range(cfg.lanes_per_direction), repeat=2):
        a, b = index[("S", i, "straight")], index[("E", j, "straight")]
        found = [(sa, sb) for other, sa, sb in road.conflicts_of(a) if other == b]
        assert len(found) == 1
        xi, yj = w * (i + 0.5), w * (j + 0.5)
        assert found[0][0] == pytest.approx(cfg.arm_length + h + yj)
        assert found[0][1] == pytest.approx(cfg.arm_length + h - xi)
        # opposite straight lanes are parallel: no conflict
        opp = index[("N", j, "straight")]
        assert not [o for o, _, _ in road.conflicts_of(a) if o == opp]


def test_conflicts_invariant_under_quarter_turn(inter):
    """The four arms are rotations of each other, so are the conflict points."""
    cfg, road, index = inter
    key_of = {v: k for k, v in index.items()}

    def rotated(lane_id: int) -> int:
        arm, i, move = key_of[lane_id]
        return index[(ARMS[(ARMS.index(arm) + 1) % 4], i, move)]

    for c in road.conflicts:
        ra, rb = rotated(c.lane_a), rotated(c.lane_b)
        matches = [(sa, sb) for other, sa, sb in road.conflicts_of(ra) if other == rb]
        # crossings are exact; a merge point is found by sampling the first lane of the pair
        # every 0.25 m, and the rotated pair may come in the other order
        tol = 1e-6 if c.kind == "cross" else 0.25
        assert any(
            sa == pytest.approx(c.s_a, abs=tol) and sb == pytest.approx(c.s_b, abs=tol)
            for sa, sb in matches
        ), (road.lanes[c.lane_a].name, road.lanes[c.lane_b].name)
        assert len(matches) == len([x for x in road.conflicts_of(c.lane_a) if x[0] == c.lane_b])


def test_conflicts_complete_against_dense_sampling(inter):
    """Every pair of lanes from different arms whose centre lines meet has a conflict point,
    and no other pair has one; lanes of one arm (shared approach, then diverging) have none."""
    _, road, index = inter
    key_of = {v: k for k, v in index.items()}
    dense = [ln.position(np.arange(0.0, ln.length, 0.05)) for ln in road.lanes]
    trees = [cKDTree(p) for p in dense]
    listed = {(c.lane_a, c.lane_b) for c in road.conflicts}
    for a, b in itertools.combinations(range(len(road.lanes)), 2):
        if key_of[a][0] == key_of[b][0]:
            assert (a, b) not in listed
            continue
        gap = float(trees[a].query(dense[b])[0].min())
        meet = gap < 0.05
        assert ((a, b) in listed) == meet, (road.lanes[a].name, road.lanes[b].name, gap)


def test_find_conflicts_simple_cross_and_merge():
    """Hand-built case: a +x lane, a +y lane crossing it at (10, 0), and a lane that joins the
    +x lane from a side road and runs on it to the same end."""
    a = Lane(0, np.array([[0.0, 0.0], [40.0, 0.0]]), 3.5, 15.0)
    b = Lane(1, np.array([[10.0, -20.0], [10.0, 20.0]]), 3.5, 15.0)
    c = Lane(2, np.array([[20.0, -20.0], [20.0, -5.0], [25.0, 0.0], [40.0, 0.0]]), 3.5, 15.0)
    conflicts = find_conflicts((a, b, c))
    kinds = {(x.lane_a, x.lane_b): x for x in conflicts}
    assert set(kinds) == {(0, 1), (0, 2)}
    cross = kinds[(0, 1)]
    assert cross.kind == "cross"
    assert (cross.s_a, cross.s_b) == (pytest.approx(10.0), pytest.approx(20.0))
    merge = kinds[(0, 2)]
    assert merge.kind == "merge"
    assert merge.s_a == pytest.approx(25.0, abs=0.5)
    road = Road((a, b, c), conflicts)
    assert road.conflicts_of(1) == [(0, pytest.approx(20.0), pytest.approx(10.0))]


# --------------------------------------------------------------------------- neighbours
def test_highway_neighbours():
    cfg = HighwayConfig(n_lanes=4)
    road = build_highway(cfg)
    assert len(road.lanes) == 4
    for i, lane in enumerate(road.lanes):
        assert lane.left == (i + 1 if i + 1 < 4 else -1)
        assert lane.right == (i - 1 if i > 0 else -1)
        assert lane.change_range == (0.0, cfg.length)
        np.testing.assert_allclose(lane.heading(np.array([0.0, 300.0])), 0.0)
    check_neighbour_offsets(road, lambda lane: lane.length)


def check_neighbour_offsets(road: Road, s_max) -> None:
    """The left neighbour lies one lane width to the left (d = +w), the right one to the right,
    and they run the same way."""
    for lane in road.lanes:
        s = np.linspace(1.0, s_max(lane) - 1.0, 7)
        for nb, sign in ((lane.left, 1.0), (lane.right, -1.0)):
            if nb < 0:
                continue
            other = road.lanes[nb]
            assert (other.left if sign < 0 else other.right) == lane.id
            _, d = lane.to_frenet(other.position(s))
            np.testing.assert_allclose(d, sign * lane.width, atol=1e-9)
            np.testing.assert_allclose(other.heading(s), lane.heading(s), atol=1e-9)


def test_intersection_neighbours(inter):
    cfg, road, index = inter
    check_neighbour_offsets(road, lambda lane: cfg.arm_length)
    n = cfg.lanes_per_direction
    for (arm, i, move), lid in index.items():
        lane = road.lanes[lid]
        assert lane.change_range == (0.0, cfg.arm_length - 5.0)
        if move != "straight":
            assert lane.left == lane.right == -1
        else:
            assert lane.left == (index[(arm, i - 1, "straight")] if i > 0 else -1)
            assert lane.right == (index[(arm, i + 1, "straight")] if i < n - 1 else -1)


def test_road_packing():
    lanes = (straight_lane(), arc_lane()[0])
    lanes = (lanes[0], Lane(1, lanes[1].points, 3.5, 15.0))
    road = Road(lanes)
    np.testing.assert_array_equal(road.offsets, [0, 3, 3 + len(lanes[1].points)])
    np.testing.assert_array_equal(road.pts[3:], lanes[1].points)
    np.testing.assert_array_equal(road.cum[:3], lanes[0].cum_s)
    xmin, xmax, ymin, ymax = road.bounds(margin=0.0)
    assert xmin == pytest.approx(min(ln.points[:, 0].min() for ln in lanes))
    assert ymax == pytest.approx(max(ln.points[:, 1].max() for ln in lanes))


@njit
def _project_points_reference(xy, pts, cum):
    """The array-based projection kernel as first written (heading at every improvement), kept
    as the reference of the allocation-free :func:`nearest_segment` / :func:`project_points`."""
    m = xy.shape[0]
    s_out, d_out, h_out = np.empty(m), np.empty(m), np.empty(m)
    for q in range(m):
        best = 1e300
        for k in range(pts.shape[0] - 1):
            ex, ey = pts[k + 1, 0] - pts[k, 0], pts[k + 1, 1] - pts[k, 1]
            seg = cum[k + 1] - cum[k]
            rx, ry = xy[q, 0] - pts[k, 0], xy[q, 1] - pts[k, 1]
            t = (rx * ex + ry * ey) / (seg * seg)
            first, last = k == 0, k == pts.shape[0] - 2
            tc = t
            if (tc < 0.0 and not first) or (tc > 1.0 and not last):
                tc = min(max(tc, 0.0), 1.0)
            px, py = rx - tc * ex, ry - tc * ey
            dist = px * px + py * py
            if dist < best:
                best = dist
                s_out[q] = cum[k] + tc * seg
                d_out[q] = (ex * ry - ey * rx) / seg
                h_out[q] = np.arctan2(ey, ex)
    return s_out, d_out, h_out


def test_projection_kernels_equal_the_reference_bit_for_bit():
    road, _ = build_intersection(IntersectionConfig())
    rng = np.random.default_rng(0)
    xy = rng.uniform(-120.0, 120.0, (400, 2))
    for lane in road.lanes:
        want = _project_points_reference(xy, lane.points, lane.cum_s)
        got = project_points(xy, lane.points, lane.cum_s)
        on_lanes = project_on_lanes(xy, np.full(len(xy), lane.id), road.pts, road.cum, road.offsets)
        for w, g, o in zip(want, got, on_lanes, strict=True):
            assert w.tobytes() == g.tobytes() == o.tobytes(), lane.name
