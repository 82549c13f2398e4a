"""Oriented-rectangle collision checks (``safe_rmm.sim.collision``)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from numba import njit

from safe_rmm.sim.collision import _corners, overlap_matrix, overlaps, rect_overlap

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
