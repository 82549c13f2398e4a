"""The numba kernels of the selection and the problem data are bit-identical to their numpy forms.

Each reference below is the numpy form the kernel replaced (the same operations on whole
arrays); inputs are random, with the edge cases drawn on purpose (exact map points, vehicles
standing or reversing, the ego off its lane centre, lane changes). Equality is exact
(``np.array_equal``), NaNs in the same places.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from safe_rmm.control.barrier_config import CROSSING, LANE_FRONT, LANE_REAR, PRECEDING
from safe_rmm.control.lane_reports import no_gaps
from safe_rmm.control.mpc_model import _cbf_residual
from safe_rmm.control.mpc_nominal import shift_inputs
from safe_rmm.control.mpc_slots import _stop_wall, fill_slots
from safe_rmm.control.select_kernels import (
    CORNER_TOL,
    Body,
    EgoRow,
    OnLane,
    frame_intervals,
    lane_cases,
    lane_heading_at,
    lane_marks,
    project_box,
    reported_forward,
    reported_rows,
)
from safe_rmm.control.selection_inputs import ON_CENTRE
from safe_rmm.sim.road import project_points
from tests.control.conftest import highway_road, intersection_road

SEEDS = range(40)


def _same(a, b) -> bool:
    return np.array_equal(np.asarray(a), np.asarray(b), equal_nan=True)


def _states(rng, n: int, road) -> np.ndarray:
    lo, hi = road.pts.min(0) - 10.0, road.pts.max(0) + 10.0
    z = np.empty((n, 4))
    z[:, :2] = rng.uniform(lo, hi, (n, 2))
    z[:, 2:] = rng.uniform(-15.0, 15.0, (n, 2)) * (rng.random((n, 1)) < 0.8)
    return z


@pytest.mark.parametrize("road", [highway_road(), intersection_road()[0]], ids=["hw", "ix"])
def test_project_box_is_the_numpy_projection(road):
    rng = np.random.default_rng(0)
    for seed in SEEDS:
        z, eps = _states(rng, 12, road), rng.uniform(0.0, 1.0, 4)
        ln = road.lanes[seed % len(road.lanes)]
        s, d, h = project_points(np.ascontiguousarray(z[:, :2]), ln.points, ln.cum_s)
        c, sn = np.abs(np.cos(h)), np.abs(np.sin(h))
        ref = (
            s,
            d,
            c * eps[0] + sn * eps[1],
            sn * eps[0] + c * eps[1],
            np.cos(h) * z[:, 2] + np.sin(h) * z[:, 3],
            c * eps[2] + sn * eps[3],
        )
        got = tuple(project_box(z, ln.points, ln.cum_s, *eps, False))
        assert all(_same(a, b) for a, b in zip(got, ref, strict=True))
        spans = _corner_spans_numpy(z, ref, eps, ln)
        got = tuple(project_box(z, ln.points, ln.cum_s, *eps, True))
        assert all(_same(a, b) for a, b in zip(got, (*ref[:2], *spans, *ref[4:]), strict=True))
        for s_i in (*s[:3], -5.0, 0.0, ln.length, ln.length + 3.0):
            k = np.clip(np.searchsorted(ln.cum_s, s_i, side="right") - 1, 0, len(ln.cum_s) - 2)
            dp = ln.points[k + 1] - ln.points[k]
            # libm's atan2, as numba compiles it: numpy's own loops (SIMD on AVX-512 machines)
            # may differ in the last bit
            assert lane_heading_at(ln.points, ln.cum_s, s_i) == math.atan2(dp[1], dp[0])


def _corner_spans_numpy(z, ref, eps, ln):
    """(E_s, E_d) of :func:`corner_spans` with numpy: the linear half-widths, raised to each
    corner's projection where it lies beyond them by more than ``CORNER_TOL``."""
    es, ed = ref[2].copy(), ref[3].copy()
    for sx in (-1.0, 1.0):
        for sy in (-1.0, 1.0):
            corner = z[:, :2] + np.array([sx * eps[0], sy * eps[1]])
            sc, dc, _ = project_points(np.ascontiguousarray(corner), ln.points, ln.cum_s)
            wide_s, wide_d = (
                np.abs(sc - ref[0]) > es + CORNER_TOL,
                np.abs(dc - ref[1]) > ed + CORNER_TOL,
            )
            es = np.where(wide_s, np.abs(sc - ref[0]), es)
            ed = np.where(wide_d, np.abs(dc - ref[1]), ed)
    return es, ed


@pytest.mark.parametrize("eps", [0.5, 5.5])
def test_the_box_reaches_its_corners_on_a_curve_and_stays_linear_on_a_straight_lane(eps):
    """On the left turn (lane 1) every corner of the box lies within the projected half-widths
    with ``corners`` and some lies outside the linear ones (negative control); on the highway's
    straight lanes the two are the same numbers."""
    road, e = intersection_road()[0], np.full(4, eps)
    ln, rng = road.lanes[1], np.random.default_rng(3)
    z = np.zeros((200, 4))
    z[:, :2] = ln.position(rng.uniform(75.0, 100.0, 200), rng.uniform(-8.0, 8.0, 200))
    lin, box = (
        project_box(z, ln.points, ln.cum_s, *e, False),
        project_box(z, ln.points, ln.cum_s, *e, True),
    )
    outside = np.zeros(len(z), dtype=bool)
    for sx in (-1.0, 1.0):
        for sy in (-1.0, 1.0):
            corner = np.ascontiguousarray(z[:, :2] + np.array([sx * eps, sy * eps]))
            sc, dc, _ = project_points(corner, ln.points, ln.cum_s)
            assert np.all(np.abs(sc - box[0]) <= box[2] + 1e-9)
            assert np.all(np.abs(dc - box[1]) <= box[3] + 1e-9)
            outside |= (np.abs(sc - lin[0]) > lin[2] + 1e-6) | (np.abs(dc - lin[1]) > lin[3] + 1e-6)
    assert outside.sum() > 20
    hw = highway_road()
    zh = _states(rng, 50, hw)
    for lane in hw.lanes:
        a, b = (project_box(zh, lane.points, lane.cum_s, *e, c) for c in (False, True))
        assert np.array_equal(a, b)


def _intervals_numpy(z, case, exact, theta, origin, times, eps, contact, no_reverse):
    def frame(xy):
        c, s = np.cos(theta), np.sin(theta)
        d = np.asarray(xy) - origin
        return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], -1)

    c, s = abs(np.cos(theta)), abs(np.sin(theta))
    ep = np.array([c * eps[0] + s * eps[1], s * eps[0] + c * eps[1]])
    ev = np.array([c * eps[2] + s * eps[3], s * eps[2] + c * eps[3]])
    out = np.empty((len(z), len(times), 4))
    t = np.asarray(times)[:, None]
    for n in range(len(z)):
        q, qv = frame(z[n, :2]), frame(z[n, 2:] + origin)
        e_p, e_v = (0.0, 0.0) if exact[n] else (ep, ev)
        vlo, vhi = qv - e_v, qv + e_v
        if no_reverse and case[n] != CROSSING:
            vlo[0], vhi[0] = max(vlo[0], 0.0), max(vhi[0], 0.0)
        plo, phi = q - e_p, q + e_p
        if case[n] == PRECEDING:
            plo[0] = max(plo[0], contact)
            phi[0] = max(phi[0], plo[0])
            plo[1], phi[1], vlo[1], vhi[1] = -1e9, 1e9, 0.0, 0.0
        lo, hi = plo + t * vlo, phi + t * vhi
        out[n] = np.stack([lo[:, 0], hi[:, 0], lo[:, 1], hi[:, 1]], -1)
    return out


def test_frame_intervals_are_the_numpy_intervals():
    rng = np.random.default_rng(1)
    for seed in SEEDS:
        m = seed % 5
        z = rng.uniform(-30.0, 30.0, (m, 4)) * (rng.random((m, 1)) < 0.8)
        case = rng.choice([PRECEDING, LANE_FRONT, LANE_REAR, CROSSING], m)
        exact = rng.random(m) < 0.3
        theta, origin = rng.uniform(-np.pi, np.pi), rng.uniform(-50.0, 50.0, 2)
        times = np.arange(11) * 0.1 if seed % 3 else np.zeros(1)
        eps = rng.uniform(0.0, 1.0, 4) * (seed % 4 != 0)
        contact = rng.uniform(2.0, 4.0)
        for no_reverse in (True, False):
            ref = _intervals_numpy(z, case, exact, theta, origin, times, eps, contact, no_reverse)
            got = frame_intervals(z, case, exact, theta, *origin, times, eps, contact, no_reverse)
            assert _same(got, ref)


def _shield_numpy(case, ds, sure, only, sign, length):
    if not sure.any():
        return
    nearest = np.min(sign * ds[sure])
    far = (sign * ds > nearest + length) & (case >= 0)
    far &= (case == only) if only >= 0 else (case != LANE_REAR)
    case[far] = -1


def _lane_cases_numpy(s, d, ed, vt, ev, ego, s_i, d_i, changing, w_lane, width, length, ah, rr):
    ds = s - s_i
    along = (vt + ev >= 0.0) & (np.arange(len(s)) != ego)
    half = 0.5 * (w_lane + width)
    if changing or abs(d_i) <= 0.5:
        lo_c, hi_c = min(0.0, d_i) - half, max(0.0, d_i) + half
    else:
        lo_c, hi_c = d_i - half, d_i + half
    can_corr = (d + ed > lo_c) & (d - ed < hi_c) & along
    can_tgt = (np.abs(d) - ed < half) & along
    sure = (d - ed > -half) & (d + ed < half)
    case = np.full(len(s), -1)
    ahead = (ds > 0.0) & (ds < ah)
    case[ahead & can_corr] = PRECEDING
    if changing:
        case[ahead & can_tgt] = LANE_FRONT
        rear = (ds <= 0.0) & (ds > -rr) & can_tgt
        case[rear] = LANE_REAR
        _shield_numpy(case, ds, rear & sure, LANE_REAR, -1.0, length)
    _shield_numpy(case, ds, ahead & sure & (case >= 0), -1, 1.0, length)
    return case


def test_lane_cases_are_the_numpy_cases():
    rng = np.random.default_rng(2)
    hits = np.zeros(3, dtype=int)
    for seed in range(400):
        n = 1 + seed % 9
        s = rng.uniform(-40.0, 80.0, n)
        d = rng.uniform(-6.0, 6.0, n) * (rng.random(n) < 0.7)
        ed, ev = rng.uniform(0.0, 1.0, n), rng.uniform(0.0, 1.0, n)
        vt = rng.uniform(-5.0, 20.0, n)
        if seed % 7 == 0:
            s[0] = np.nan
            d[0] = np.nan
        args = (s, d, ed, vt, ev, seed % n, 10.0, rng.choice([0.0, -0.3, 0.9, -2.5, 3.0]))
        for changing in (False, True):
            rest = (changing, 3.5, 1.8, 4.5, 60.0, 30.0)
            ego, body = EgoRow(*args[5:], changing), Body(*rest[1:])
            got = lane_cases(OnLane(*args[:5]), ego, body)
            assert _same(got, _lane_cases_numpy(*args, *rest)), seed
            hits += [(got == c).any() for c in (PRECEDING, LANE_FRONT, LANE_REAR)]
    assert (hits > 20).all(), hits  # every case drawn


def test_slots_and_residuals_are_the_numpy_forms():
    rng = np.random.default_rng(3)
    for seed in SEEDS:
        k, m, n1 = seed % 4, 4, 11
        iv_nb = rng.uniform(-20.0, 40.0, (k, n1, 4))
        par_nb = rng.uniform(0.5, 2.0, (k, 4))
        cases = rng.choice([PRECEDING, LANE_FRONT, LANE_REAR, CROSSING], k)
        stop = np.array([0.3, 5.0, 5.5, -1.0, 4.0]) if seed % 2 else np.empty(0)
        iv, par, active = fill_slots(iv_nb, par_nb, cases, m, n1, 0.0, stop, 0.1, 6.0)
        ref_iv = np.empty((m, n1, 4))
        ref_iv[:, :, 1] = ref_iv[:, :, 3] = 1e3
        ref_iv[:, :, 0] = ref_iv[:, :, 2] = 1e3 - 1.0
        ref_par = np.empty((m, 5))
        ref_par[:] = (1.0, 1.0, 1.0, -1.0, 0.0)
        ref_act = np.zeros(m, dtype=bool)
        if k:
            ref_iv[:k], ref_par[:k, :4], ref_act[:k] = iv_nb, par_nb, True
            wall = np.inf
            for j in range(k):
                if cases[j] in (PRECEDING, LANE_FRONT):
                    u = max((iv_nb[j, 1, 0] - iv_nb[j, 0, 0]) / 0.1, 0.0)
                    wall = min(wall, iv_nb[j, 0, 0] + u * u / (2.0 * 6.0) - 5.5)
            assert _stop_wall(iv_nb, cases, 0.1, 6.0, 5.5) == wall
            if len(stop) and np.isfinite(wall):
                ref_iv[m - 1, :, 0], ref_par[m - 1], ref_act[m - 1] = wall, stop, True
        assert _same(iv, ref_iv) and _same(par, ref_par) and _same(active, ref_act)
        val, shift = rng.uniform(-2.0, 3.0, (m, n1)), np.minimum(rng.uniform(-1, 1, m), 0.0)
        res = val[:, 1:] - (1 - 0.25) * val[:, :-1] - 0.25 * shift[:, None]
        got_res, got_val = _cbf_residual(val, shift, active, 0.25)
        assert _same(got_res, np.where(active[:, None], res, np.inf))
        assert _same(got_val, np.where(active[:, None], val, np.inf))
        us, frac = rng.uniform(-3.0, 3.0, (10, 2)), rng.uniform(0.0, 1.0)
        assert _same(
            shift_inputs(us, frac), (1.0 - frac) * us + frac * np.vstack([us[1:], us[-1:]])
        )


@pytest.mark.parametrize("inside", [True, False])
def test_an_ego_within_on_centre_has_its_lane_as_corridor(inside):
    """Not changing lanes and within ``ON_CENTRE`` of its lane's centre, the ego's corridor is
    the lane (a vehicle ahead near the lane's far edge is preceding); just beyond it (a held
    change) the band where the ego is, which that vehicle is not in. (Ties the kernel to the
    constant: numba's cache does not see a change of an imported global.)"""
    w, width = 3.5, 1.8
    half = 0.5 * (w + width)
    d_i = -(ON_CENTRE - 0.05) if inside else -(ON_CENTRE + 0.05)
    s, d = np.array([10.0, 30.0]), np.array([0.0, half - 0.5 * ON_CENTRE])
    zero, vt = np.zeros(2), np.array([0.0, 8.0])
    on, body = OnLane(s, d, zero, vt, zero), Body(w, width, 4.5, 60.0, 30.0)
    case = lane_cases(on, EgoRow(0, 10.0, d_i, False), body)
    assert list(case) == ([-1, PRECEDING] if inside else [-1, -1])


@pytest.mark.parametrize("road", [highway_road(), intersection_road()[0]], ids=["hw", "ix"])
def test_lane_marks_is_project_clip_and_lane_cases(road):
    """The fused :func:`lane_marks` equals its steps: :func:`~safe_rmm.control.crossings.
    project`, ``neighbours._clip_to_reports`` where reports are used, :func:`lane_cases`."""
    from safe_rmm.control.crossings import project
    from safe_rmm.control.neighbours import _clip_to_reports

    rng = np.random.default_rng(6)
    marked = 0
    for seed in range(120):
        n, lane = 2 + seed % 9, seed % len(road.lanes)
        ln = road.lanes[lane]
        z = _states(rng, n, road)
        s_i, d_i = rng.uniform(0.0, ln.length), rng.choice([0.0, 0.3, -0.9, 2.0])
        for j in range(n):  # most of them near the ego's lane and the ego
            if rng.random() < 0.7:
                z[j, :2] = ln.position(s_i + rng.uniform(-40.0, 70.0), rng.uniform(-4.0, 4.0))
        eps = rng.uniform(0.0, 1.0, 4) * (seed % 4 != 0)
        reports = np.where(rng.random((n, len(road.lanes))) < 0.3, rng.uniform(0.5, 2.0), 0.0)
        used = rng.random(n) < 0.6 if seed % 2 else None
        for changing in (False, True):
            ego = EgoRow(seed % n, s_i, d_i, changing)
            body = Body(ln.width, 1.8, 4.5, 60.0, 30.0)
            s, d, _, ed, vt, ev = project(road, lane, z, eps)
            if used is not None:
                d, ed = _clip_to_reports(road, lane, z, reports, used, d, ed, eps)
            ref = lane_cases(OnLane(s, d, ed, vt, ev), ego, body)
            pack = (road.pts, road.cum, road.offsets, float(np.hypot(eps[0], eps[1])), True)
            got = lane_marks(z, reports, used, pack, lane, eps, ego, body, no_gaps(len(z)))
            assert _same(got, ref), seed
            marked += int((got >= 0).sum())
    assert marked > 100


@pytest.mark.parametrize("road", [highway_road(), intersection_road()[0]], ids=["hw", "ix"])
def test_reported_rows_and_forward_are_the_numpy_forms(road):
    """:func:`reported_rows` and :func:`reported_forward` against the numpy forms of
    ``neighbours._reported`` and ``neighbours._reported_forward`` they replaced."""
    rng = np.random.default_rng(7)
    n_lanes, verdicts = len(road.lanes), set()
    for seed in range(200):
        n = 1 + seed % 8
        reports = np.where(rng.random((n, n_lanes)) < 0.3, rng.uniform(0.5, 2.0), 0.0)
        if seed % 5 == 0:
            reports[0, 0] = np.nan  # neither reported nor used
        kind = rng.integers(0, 2, n)
        for only in (-1, 0):
            who = np.ones(n, dtype=bool) if only < 0 else kind == only
            assert _same(reported_rows(reports, kind, only), who & (reports > 0.0).any(axis=1))
        z, lane = _states(rng, n, road), seed % n_lanes
        theta = rng.uniform(-np.pi, np.pi)
        for j in range(n):
            ref = True
            for other in np.nonzero(reports[j] > 0.0)[0]:
                ln = road.lanes[int(other)]
                h = project_points(z[j : j + 1, :2].copy(), ln.points, ln.cum_s)[2][0]
                if other != lane and np.cos(h - theta) <= 0.0:
                    ref = False
                    break
            got = reported_forward(
                z[j, 0], z[j, 1], reports[j], lane, theta, road.pts, road.cum, road.offsets
            )
            assert got == ref, seed
            verdicts.add(bool(got))
    assert verdicts == {True, False}
