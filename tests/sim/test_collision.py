"""Oriented-rectangle collision checks and the substep collision detection of ``advance``."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from numba import njit

from safe_rmm.sim.collision import _corners, overlap_matrix, overlaps, rect_overlap
from safe_rmm.sim.dynamics import VehicleConfig, truth_substep
from safe_rmm.sim.world import advance

L, W = 4.5, 1.8


def hit(a, b) -> bool:
    return bool(rect_overlap(*a, *b))


def corners(x, y, psi, length, width) -> np.ndarray:
    """Counter-clockwise corners, computed independently of the module under test."""
    local = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]]) * [length / 2, width / 2]
    rot = np.array([[np.cos(psi), -np.sin(psi)], [np.sin(psi), np.cos(psi)]])
    return local @ rot.T + [x, y]


def _seg_dist(p, a, b) -> float:
    ab = b - a
    t = np.clip(np.dot(p - a, ab) / np.dot(ab, ab), 0.0, 1.0)
    return float(np.linalg.norm(p - (a + t * ab)))


def _cross(u, v) -> float:
    return float(u[0] * v[1] - u[1] * v[0])


def _inside(p, poly) -> bool:
    """Point in a counter-clockwise convex polygon."""
    for k in range(4):
        a, b = poly[k], poly[(k + 1) % 4]
        if (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]) < 0:
            return False
    return True


def reference_overlap(ra, rb) -> tuple[bool, float]:
    """Brute-force reference (no separating axes): intersect iff a corner lies inside the other
    rectangle or two edges cross. Also returns the smallest corner-to-edge distance, used to skip
    cases too close to contact to call."""
    pa, pb = corners(*ra), corners(*rb)
    margin = min(
        min(_seg_dist(p, q[k], q[(k + 1) % 4]) for k in range(4))
        for p, q in [(p, pb) for p in pa] + [(p, pa) for p in pb]
    )
    if any(_inside(p, pb) for p in pa) or any(_inside(p, pa) for p in pb):
        return True, margin
    for i in range(4):
        a0, a1 = pa[i], pa[(i + 1) % 4]
        for j in range(4):
            b0, b1 = pb[j], pb[(j + 1) % 4]
            d1 = _cross(a1 - a0, b0 - a0)
            d2 = _cross(a1 - a0, b1 - a0)
            d3 = _cross(b1 - b0, a0 - b0)
            d4 = _cross(b1 - b0, a1 - b0)
            if d1 * d2 < 0 and d3 * d4 < 0:
                return True, margin
    return False, margin


@pytest.mark.parametrize("psi", [0.0, np.pi / 2, np.pi / 3, -2.2])
def test_touching_counts_and_one_centimetre_gap_does_not(psi):
    c, s = np.cos(psi), np.sin(psi)
    a = (1.0, 2.0, psi, L, W)
    for gap_dir, extent in [((c, s), L), ((-s, c), W)]:  # bumper to bumper, side by side
        for dist, expected in [(extent, True), (extent + 0.01, False), (extent - 0.3, True)]:
            b = (1.0 + dist * gap_dir[0], 2.0 + dist * gap_dir[1], psi, L, W)
            assert hit(a, b) is expected, (gap_dir, dist)
            assert hit(b, a) is expected


def test_corner_to_corner_touch():
    """Diagonal neighbours touching at one corner: the centre distance equals the sum of the
    circumscribed radii, the early circle test must not reject it."""
    for sx, sy in [(1, 1), (1, -1), (-1, 1), (-1, -1)]:
        a = (0.0, 0.0, 0.0, L, W)
        b = (sx * L, sy * W, 0.0, L, W)
        assert hit(a, b), (sx, sy)
        assert not hit(a, (sx * (L + 0.01), sy * W, 0.0, L, W))
        assert not hit(a, (sx * L, sy * (W + 0.01), 0.0, L, W))


@settings(max_examples=300, deadline=None)
@given(
    st.floats(-np.pi, np.pi),
    st.floats(0.5, 6.0),
    st.floats(0.3, 2.5),
    st.floats(-50, 50),
    st.floats(-50, 50),
)
def test_corner_to_corner_touch_any_orientation(psi, length, width, x, y):
    """Same-heading diagonal neighbours touching at one corner, at any heading and size."""
    c, s = np.cos(psi), np.sin(psi)
    off = np.array([c * length - s * width, s * length + c * width])
    a = (x, y, psi, length, width)
    assert hit(a, (x + off[0], y + off[1], psi, length, width))
    assert hit((x + off[0], y + off[1], psi, length, width), a)
    assert not hit(a, (x + 1.002 * off[0], y + 1.002 * off[1], psi, length, width))


def test_overlapping_and_contained():
    assert hit((0, 0, 0, L, W), (1.0, 0.5, 0.3, L, W))
    assert hit((0, 0, 0, L, W), (0, 0, 0, 1.0, 0.5))  # fully inside
    assert hit((0, 0, 0, 1.0, 0.5), (0, 0, 0, L, W))
    assert hit((0, 0, 0, L, W), (0, 0, np.pi / 2, L, W))  # a cross


def test_rotated_bounding_circles_overlap_but_bodies_do_not():
    q = np.pi / 4
    n = np.array([-np.sin(q), np.cos(q)])  # normal of a 45 degree body
    a = (0.0, 0.0, q, L, W)
    b = (2.0 * n[0], 2.0 * n[1], q, L, W)  # side by side, 0.2 m apart
    r = 0.5 * np.hypot(L, W)
    assert 2.0 < 2 * r  # circles overlap
    assert not hit(a, b)
    assert hit(a, (1.8 * n[0], 1.8 * n[1], q, L, W))  # touching sides
    # mirror images about x = 0 at 45 and 135 degrees ("/\\"): their nearest corners are
    # 2 (dx - 3.15 / sqrt 2) apart, their circles overlap while 2 dx < 2 r
    reach = 0.5 * (L + W) / np.sqrt(2)
    for dx, expected in [
        (reach + 0.1, False),
        (reach + 0.005, False),
        (reach, True),
        (reach - 0.1, True),
    ]:
        assert 2 * dx < 2 * r
        a, b = (-dx, 0.0, q, L, W), (dx, 0.0, 3 * q, L, W)
        assert hit(a, b) is expected, dx
        assert hit(b, a) is expected


def test_axis_aligned_boxes_overlap_but_oriented_bodies_do_not():
    """Two long thin bodies at 45 degrees whose axis-aligned bounding boxes overlap."""
    q = np.pi / 4
    a = (0.0, 0.0, q, 6.0, 0.5)
    b = (2.5, -2.5, q, 6.0, 0.5)  # shifted along a's normal by 3.54 m
    assert not hit(a, b)
    assert reference_overlap(a, b)[0] is False


@settings(max_examples=300, deadline=None)
@given(
    st.floats(-6, 6),
    st.floats(-6, 6),
    st.floats(-np.pi, np.pi),
    st.floats(-np.pi, np.pi),
    st.floats(0.5, 6.0),
    st.floats(0.3, 2.5),
    st.floats(0.5, 6.0),
    st.floats(0.3, 2.5),
)
def test_matches_brute_force_reference(x, y, pa, pb, la, wa, lb, wb):
    ra, rb = (0.0, 0.0, pa, la, wa), (x, y, pb, lb, wb)
    expected, margin = reference_overlap(ra, rb)
    assume(margin > 1e-6)  # too close to contact to call either way
    assert hit(ra, rb) is expected
    assert hit(rb, ra) is expected


@settings(max_examples=50, deadline=None)
@given(st.floats(-np.pi, np.pi), st.floats(-50, 50), st.floats(-50, 50))
def test_invariant_under_rigid_motion(theta, tx, ty):
    rng = np.random.default_rng(7)
    c, s = np.cos(theta), np.sin(theta)
    for _ in range(10):
        xa, ya, xb, yb = rng.uniform(-4, 4, 4)
        pa, pb = rng.uniform(-np.pi, np.pi, 2)
        ra, rb = (xa, ya, pa, L, W), (xb, yb, pb, L, W)
        expected, margin = reference_overlap(ra, rb)
        if margin < 1e-6:
            continue
        moved = [
            (c * r[0] - s * r[1] + tx, s * r[0] + c * r[1] + ty, r[2] + theta, L, W)
            for r in (ra, rb)
        ]
        assert hit(*moved) is expected


def test_overlaps_wrapper():
    assert overlaps(np.array([0, 0, 0, L, W]), np.array([L, 0, 0, L, W]))
    assert not overlaps(np.array([0, 0, 0, L, W]), np.array([L + 0.01, 0, 0, L, W]))


def test_overlap_matrix_upper_triangle():
    state = np.array(
        [
            [0.0, 0.0, 0.0, 0, 0, 0],
            [4.0, 0.0, 0.0, 0, 0, 0],  # overlaps 0
            [20.0, 0.0, np.pi / 2, 0, 0, 0],
            [20.0, 3.0, np.pi / 2, 0, 0, 0],  # overlaps 2 (1.5 m longitudinal overlap)
            [100.0, 0.0, 0.0, 0, 0, 0],
        ]
    )
    n = len(state)
    length, width = np.full(n, L), np.full(n, W)
    m = overlap_matrix(state, length, width)
    assert m.shape == (n, n) and m.dtype == np.bool_
    expected = np.zeros((n, n), dtype=bool)
    expected[0, 1] = expected[2, 3] = True
    np.testing.assert_array_equal(m, expected)
    # per-vehicle sizes are used: shrink vehicle 1 so that it no longer reaches vehicle 0
    length[1] = 2.0
    assert not overlap_matrix(state, length, width)[0, 1]


# ------------------------------------------------------------------ advance (substep checks)
SPEED = 30.0
TICK, SUB = 0.05, 0.01


def crossing_state(lead: float, offset: float) -> np.ndarray:
    """Vehicle 0 drives +x on y = 0 from x = -lead; vehicle 1 drives +y on x = 0 from
    y = -lead - offset. Both axis aligned, so they overlap iff the relative position
    (-u, u - offset), u = 30 t - lead, lies in the 6.3 m x 6.3 m box: u in
    [offset - 3.15, 3.15]."""
    return np.array(
        [[-lead, 0.0, 0.0, SPEED, 0.0, 0.0], [0.0, -lead - offset, np.pi / 2, SPEED, 0.0, 0.0]]
    )


def positions_at(t: float, lead: float, offset: float) -> np.ndarray:
    st_ = crossing_state(lead, offset)
    st_[0, 0] += SPEED * t
    st_[1, 1] += SPEED * t
    return st_


def run_advance(state, duration, tick=TICK, sub=SUB, cfg=None):
    cfg = cfg or VehicleConfig(v_max=40.0)
    n = len(state)
    length, width = np.full(n, cfg.length), np.full(n, cfg.width)
    touching = np.zeros((n, n), dtype=np.bool_)
    cmds = np.zeros((n, 2))
    events, t = [], 0.0
    n_sub = int(round(tick / sub))
    for _ in range(int(round(duration / tick))):
        rows = advance(state, cmds, cfg.truth_params(), sub, n_sub, length, width, touching, t)
        events.extend(rows.tolist())
        t += tick
    return events, touching


def test_fast_crossing_caught_between_control_ticks():
    lead, offset = 10.0, 5.7
    half = 0.5 * (L + W)
    t_in, t_out = (lead + offset - half) / SPEED, (lead + half) / SPEED
    assert 0 < t_out - t_in < TICK
    # sanity: a checker that only looked at control ticks would miss this collision
    ticks = np.arange(0.0, 1.0 + 1e-9, TICK)
    length, width = np.full(2, L), np.full(2, W)
    assert not any(
        overlap_matrix(positions_at(t, lead, offset), length, width).any() for t in ticks
    )
    assert any(
        overlap_matrix(positions_at(t, lead, offset), length, width).any()
        for t in np.arange(0.0, 1.0, SUB)
    )
    events, touching = run_advance(crossing_state(lead, offset), 1.0)
    assert len(events) == 1
    i, j, t, rel = events[0]
    assert (i, j) == (0, 1)
    assert t_in - 1e-9 <= t <= t_in + SUB + 1e-9  # the first substep inside the overlap window
    assert rel == pytest.approx(SPEED * np.sqrt(2))
    assert not touching[0, 1]  # they have separated again by the end


def test_collision_onset_recorded_once():
    """Vehicle 1 drives through a stopped vehicle 0 (no crash handling inside ``advance``):
    the overlap lasts many substeps and ticks, but there is one onset."""
    state = np.array([[0.0, 0.0, 0.0, 0.0, 0.0, 0.0], [-10.0, 0.5, 0.0, 5.0, 0.0, 0.0]])
    events, _ = run_advance(state, 4.0)
    assert len(events) == 1
    i, j, t, rel = events[0]
    assert (i, j) == (0, 1)
    assert t == pytest.approx((10.0 - L) / 5.0, abs=SUB + 1e-9)
    assert rel == pytest.approx(5.0)


def test_new_onset_after_separation_and_several_pairs():
    """A fast vehicle passes through two stopped ones in turn: one onset per pair."""
    state = np.array(
        [
            [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            [20.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            [-10.0, 0.0, 0.0, 10.0, 0.0, 0.0],
        ]
    )
    events, _ = run_advance(state, 4.0)
    pairs = [(int(e[0]), int(e[1])) for e in events]
    assert pairs == [(0, 2), (1, 2)]
    assert events[0][2] < events[1][2]
    # a pair that separates and meets again counts twice: vehicle 0 drives two laps of a
    # 10 m circle through vehicle 1, stopped on the far side
    cfg = VehicleConfig(v_max=40.0, accel_lag=0.0, steer_lag=0.0, steer_rate_max=1e9)
    r = cfg.wheelbase / 0.2  # 10 m turning radius
    state = np.array(
        [[0.0, 0.0, 0.0, 10.0, 0.0, 0.2], [0.0, 2 * r, np.pi / 2, 0.0, 0.0, 0.0]]
    )  # stopped on the far side
    n = 2
    length, width = np.full(n, cfg.length), np.full(n, cfg.width)
    touching = np.zeros((n, n), dtype=np.bool_)
    cmds = np.array([[0.0, 0.2], [0.0, 0.0]])
    lap = 2 * np.pi * r / 10.0
    rows = advance(
        state,
        cmds,
        cfg.truth_params(),
        SUB,
        int(round(2 * lap / SUB)) + 10,
        length,
        width,
        touching,
        0.0,
    )
    assert len(rows) == 2
    assert rows[1, 2] - rows[0, 2] == pytest.approx(lap, abs=2 * SUB)


def test_advance_without_collisions_returns_empty():
    state = np.array([[0.0, 0.0, 0.0, 10.0, 0.0, 0.0], [0.0, 3.75, 0.0, 10.0, 0.0, 0.0]])
    events, touching = run_advance(state, 2.0)
    assert events == []
    assert not touching.any()


def test_advance_agrees_with_rect_overlap():
    """``advance`` reports an onset for exactly the pairs ``rect_overlap`` calls overlapping
    (stationary vehicles, one substep), corner contacts included."""
    rng = np.random.default_rng(3)
    cfg = VehicleConfig()
    for _ in range(300):
        psi = rng.uniform(-np.pi, np.pi)
        c, s = np.cos(psi), np.sin(psi)
        off = np.array([c * L - s * W, s * L + c * W]) * rng.choice([1.0, 1.002, 0.9])
        state = np.array([[0.0, 0.0, psi, 0, 0, 0], [off[0], off[1], psi, 0, 0, 0]])
        expected = hit(state[0, :3].tolist() + [L, W], state[1, :3].tolist() + [L, W])
        rows = advance(
            state,
            np.zeros((2, 2)),
            cfg.truth_params(),
            SUB,
            1,
            np.full(2, L),
            np.full(2, W),
            np.zeros((2, 2), dtype=np.bool_),
            0.0,
        )
        assert len(rows) == int(expected)


@njit
def _corners_reference(x, y, psi, length, width):
    """The corners as first written, (4, 2) by a sign loop: the reference of the tuple form."""
    c, s = np.cos(psi), np.sin(psi)
    hl, hw = 0.5 * length, 0.5 * width
    out = np.empty((4, 2))
    signs = ((1.0, 1.0), (1.0, -1.0), (-1.0, -1.0), (-1.0, 1.0))
    for k in range(4):
        sl, sw = signs[k]
        out[k, 0] = x + sl * hl * c - sw * hw * s
        out[k, 1] = y + sl * hl * s + sw * hw * c
    return out


def test_corners_equal_the_reference_bit_for_bit():
    rng = np.random.default_rng(0)
    for _ in range(2000):
        x, y, psi = rng.uniform(-50, 50), rng.uniform(-50, 50), rng.uniform(-7, 7)
        length, width = rng.uniform(1, 6), rng.uniform(0.5, 3)
        got = np.array(_corners(x, y, psi, length, width))
        assert got.tobytes() == _corners_reference(x, y, psi, length, width).tobytes()


def test_substep_loop_equals_truth_substep_per_vehicle():
    """advance_into runs the truth model on scalars; the per-vehicle public kernel agrees."""
    rng = np.random.default_rng(1)
    params = VehicleConfig().truth_params()
    n = 5
    state = np.column_stack(
        [
            rng.uniform(0, 200, n),
            rng.uniform(0, 200, n),
            rng.uniform(-3, 3, n),
            rng.uniform(0, 20, n),
            rng.uniform(-5, 3, n),
            rng.uniform(-0.5, 0.5, n),
        ]
    )
    cmds = np.column_stack([rng.uniform(-6, 4, n), rng.uniform(-0.7, 0.7, n)])
    ref = state.copy()
    sizes = np.full(n, 0.1)  # tiny bodies far apart: no collisions
    advance(state, cmds, params, 0.01, 25, sizes, sizes, np.zeros((n, n), dtype=np.bool_), 0.0)
    for _ in range(25):
        for i in range(n):
            truth_substep(ref, i, cmds[i, 0], cmds[i, 1], params, 0.01)
    assert state.tobytes() == ref.tobytes()
