"""numba kernels of the neighbour selection and the barrier frame (one robust-MPC tick).

Each kernel computes, element by element and in the same order of floating-point operations,
what :mod:`~safe_rmm.control.neighbours` and :mod:`~safe_rmm.control.crossings` computed with
numpy on small arrays (where numpy's per-call overhead was most of the time): the results are
bit-identical, which ``tests/control/test_select_kernels.py`` checks against the numpy forms.
``max(x, 0.0)`` is written as Python's builtin evaluates it (``x`` unless ``0.0 > x``), so
that signed zeros and NaNs come out the same.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from safe_rmm.control.barrier_config import CROSSING, LANE_FRONT, LANE_REAR, PRECEDING
from safe_rmm.control.lane_reports import report_bands
from safe_rmm.control.selection_inputs import ON_CENTRE
from safe_rmm.sim.road import project_point


@njit(cache=True, inline="always")
def pymax(a, b):
    """Python's ``max(a, b)`` for floats: ``a`` unless ``b > a``."""
    return b if b > a else a


@njit(cache=True, inline="always")
def pymin(a, b):
    """Python's ``min(a, b)`` for floats: ``a`` unless ``b < a``."""
    return b if b < a else a


@njit(cache=True)
def project_box(z, pts, cum, e0, e1, e2, e3, corners):
    """Perceived states ``z`` (n, >= 4) on the lane polyline ``pts`` (arc lengths ``cum``).

    Returns one (6, n) array, its rows (s, d, E_s, E_d, v_along, E_v): arc length and offset
    [m], the half-widths along / across the lane of the (x, y) error box (e0, e1) [m] (with
    ``corners``, reaching its corners' projections: :func:`corner_spans`), the speed along the
    lane and the half-width of the (vx, vy) box (e2, e3) along it [m/s]. (One array: each
    array a kernel returns costs a boxing, more than the work here.)
    """
    n = z.shape[0]
    out = np.empty((6, n))
    for q in range(n):
        out[0, q], out[1, q], h = project_point(z[q, 0], z[q, 1], pts, cum, 0, pts.shape[0])
        ch, sh = np.cos(h), np.sin(h)
        c, sn = np.abs(ch), np.abs(sh)
        out[2, q], out[3, q] = c * e0 + sn * e1, sn * e0 + c * e1
        if corners:
            out[2, q], out[3, q] = corner_spans(
                z[q, 0], z[q, 1], out[0, q], out[1, q], out[2, q], out[3, q], e0, e1,
                pts, cum, 0, pts.shape[0],
            )  # fmt: skip
        out[4, q] = ch * z[q, 2] + sh * z[q, 3]
        out[5, q] = c * e2 + sn * e3
    return out


CORNER_TOL = 1e-9
"""[m] A corner's projection widens a box half-width only beyond this (on a straight lane the
corners lie on the linear bound up to rounding, which must not change it)."""


@njit(cache=True)
def corner_spans(x, y, s, d, es, ed, e0, e1, pts, cum, a, b):
    """The half-widths (E_s, E_d) [m] along / across a lane of the (x, y) error box (half
    sides e0, e1) around a perceived point (x, y) projected at (s, d) on the lane
    ``pts[a:b]``: the linear ones ``es``, ``ed`` (the box's extent along the lane's heading at
    the projection: exact on a straight lane), widened to reach the projections of the box's
    four corners.

    On a curve the linear extent misses the corners: a box 7.8 m from a left turn's centre
    line, perceived at the (+5.5, +5.5) m vertex of the truth, had the truth 2 cm beyond its
    linear E_d and 22 cm beyond its E_s (the ``adv_ctrl`` episodes 4177020438 and, on
    intersection_dense, 1362199694). The arc length's extremes over the box are at its
    corners while the box holds no centre of the lane's curvature (its level sets, the lane's
    normals, cross each edge once); the offset's are at the corners on the lane's convex side
    and can lie inside an edge on the side the lane curves towards.
    """
    for sx in (-1.0, 1.0):
        for sy in (-1.0, 1.0):
            sc, dc, _h = project_point(x + sx * e0, y + sy * e1, pts, cum, a, b)
            if np.abs(sc - s) > es + CORNER_TOL:
                es = np.abs(sc - s)
            if np.abs(dc - d) > ed + CORNER_TOL:
                ed = np.abs(dc - d)
    return es, ed


@njit(cache=True)
def lane_heading_at(pts, cum, s):
    """Direction of travel [rad] of the lane polyline ``pts`` at arc length ``s``
    (:meth:`safe_rmm.sim.road.Lane.heading` for a scalar)."""
    k = np.searchsorted(cum, s, side="right") - 1
    k = min(max(k, 0), cum.shape[0] - 2)
    return np.arctan2(pts[k + 1, 1] - pts[k, 1], pts[k + 1, 0] - pts[k, 0])


@njit(cache=True)
def frame_intervals(z, case, exact, theta, ox, oy, times, eps, contact, no_reverse):
    """(m, len(times), 4) frame intervals of neighbours (:meth:`Selection.intervals`).

    ``z`` (m, 4) perceived (x, y, vx, vy), ``case`` (m,) their cases, ``exact`` (m,) map
    points without perception error; the frame has heading ``theta`` [rad] and origin
    (``ox``, ``oy``) [m]; ``eps`` (4,) the error bounds; ``contact`` [m] the in-path distance.
    """
    c, s = np.cos(theta), np.sin(theta)
    ca, sa = np.abs(c), np.abs(s)
    ep0, ep1 = ca * eps[0] + sa * eps[1], sa * eps[0] + ca * eps[1]
    ev0, ev1 = ca * eps[2] + sa * eps[3], sa * eps[2] + ca * eps[3]
    m, nt = z.shape[0], times.shape[0]
    out = np.empty((m, nt, 4))
    for n in range(m):
        dx, dy = z[n, 0] - ox, z[n, 1] - oy
        q0, q1 = c * dx + s * dy, -s * dx + c * dy
        wx, wy = (z[n, 2] + ox) - ox, (z[n, 3] + oy) - oy  # rotation only
        qv0, qv1 = c * wx + s * wy, -s * wx + c * wy
        if exact[n]:
            a0, a1, b0, b1 = 0.0, 0.0, 0.0, 0.0
        else:
            a0, a1, b0, b1 = ep0, ep1, ev0, ev1
        vlo0, vlo1, vhi0, vhi1 = qv0 - b0, qv1 - b1, qv0 + b0, qv1 + b1
        if no_reverse and case[n] != CROSSING:
            vlo0, vhi0 = pymax(vlo0, 0.0), pymax(vhi0, 0.0)
        plo0, plo1, phi0, phi1 = q0 - a0, q1 - a1, q0 + a0, q1 + a1
        if case[n] == PRECEDING:  # in-path hypothesis: not overlapping now, lateral 0
            plo0 = pymax(plo0, contact)
            phi0 = pymax(phi0, plo0)
            plo1, phi1, vlo1, vhi1 = -1e9, 1e9, 0.0, 0.0
        for k in range(nt):
            t = times[k]
            out[n, k, 0] = plo0 + t * vlo0
            out[n, k, 1] = phi0 + t * vhi0
            out[n, k, 2] = plo1 + t * vlo1
            out[n, k, 3] = phi1 + t * vhi1
    return out


# Columns of a neighbour packed as one row (:meth:`~safe_rmm.control.neighbours.Selection.packed`):
# perceived (x, y, vx, vy), case, exact, forward (0/1), ellipse (a, b, v0), fixed_speed.
ROW_CASE, ROW_EXACT, ROW_FORWARD, ROW_ELLIPSE, ROW_FIXED, ROW_WIDTH = 4, 5, 6, 7, 10, 11


@njit(cache=True)
def neighbour_intervals(rows, frame, times, eps, no_reverse):
    """(k, len(times), 4) frame intervals of the packed neighbours ``rows`` (k, ROW_WIDTH) in
    ``frame`` = (theta [rad], origin x, y, contact [m]) (:meth:`Selection.intervals`): with
    ``no_reverse``, only the rows marked forward are kept from moving backward."""
    z, case, exact = rows[:, :4], rows[:, ROW_CASE].astype(np.int64), rows[:, ROW_EXACT] != 0.0
    theta, ox, oy, contact = frame
    out = frame_intervals(z, case, exact, theta, ox, oy, times, eps, contact, no_reverse)
    if no_reverse and (rows[:, ROW_FORWARD] == 0.0).any():
        back = frame_intervals(z, case, exact, theta, ox, oy, times, eps, contact, False)
        for j in range(rows.shape[0]):
            if rows[j, ROW_FORWARD] == 0.0:
                out[j] = back[j]
    return out


@njit(cache=True)
def _shield_nb(case, ds, sure, only, sign, length):
    """Drop candidates hidden behind the nearest vehicle surely in the band (``sign`` side)."""
    n = case.shape[0]
    found, nearest = False, np.inf
    for j in range(n):
        if sure[j]:
            v = sign * ds[j]
            if not found:
                found, nearest = True, v
            elif v != v or nearest != nearest:
                nearest = np.nan
            elif v < nearest:
                nearest = v
    if not found:
        return
    for j in range(n):
        if sign * ds[j] > nearest + length and case[j] >= 0:
            if (only >= 0 and case[j] == only) or (only < 0 and case[j] != LANE_REAR):
                case[j] = -1


class OnLane(NamedTuple):
    """The others on the ego lane, each (n,): perceived arc length ``s`` and offset ``d`` [m],
    ``ed`` the half-width of the box across the lane [m], ``vt`` / ``ev`` the speed along it
    and its half-width [m/s]."""

    s: np.ndarray
    d: np.ndarray
    ed: np.ndarray
    vt: np.ndarray
    ev: np.ndarray


class EgoRow(NamedTuple):
    """The ego as the lane kernels see it: its ``world_index``, arc length ``s`` and offset
    ``d`` on its lane [m], and whether a lane change is under way (``changing``)."""

    world_index: int
    s: float
    d: float
    changing: bool


class Body(NamedTuple):
    """The lane kernels' geometry [m]: ``lane_width``, the body's ``width`` and ``length``, the
    look-ahead (``ahead``) and look-back (``rear``) ranges."""

    lane_width: float
    width: float
    length: float
    ahead: float
    rear: float


@njit(cache=True)
def lane_cases(on, ego, body):
    """Cases (i) and (ii) of every vehicle (-1: none), shielded (module doc of
    :mod:`~safe_rmm.control.neighbours`): ``on`` the others on the ego lane (:class:`OnLane`),
    ``ego`` (:class:`EgoRow`), ``body`` (:class:`Body`)."""
    s, d, ed, vt, ev = on
    ego_index, s_i, d_i, changing = ego
    w_lane, width, length, ahead, rear = body
    n = s.shape[0]
    half = 0.5 * (w_lane + width)
    # ON_CENTRE is frozen into the cached kernel: after changing it, clear this module's
    # numba cache (test_select_kernels ties the two)
    if changing or abs(d_i) <= ON_CENTRE:  # the lane and the ego (a change: from it to the lane)
        lo_c = (d_i if d_i < 0.0 else 0.0) - half
        hi_c = (d_i if d_i > 0.0 else 0.0) + half
    else:  # a change held off the new lane: the band where the ego is
        lo_c, hi_c = d_i - half, d_i + half
    case = np.full(n, -1, dtype=np.int64)
    ds = np.empty(n)
    sure = np.empty(n, dtype=np.bool_)
    is_ahead = np.empty(n, dtype=np.bool_)
    rear_sure = np.zeros(n, dtype=np.bool_)
    for j in range(n):
        ds[j] = s[j] - s_i
        along = (vt[j] + ev[j] >= 0.0) and j != ego_index  # could travel the ego's way
        can_corr = (d[j] + ed[j] > lo_c) and (d[j] - ed[j] < hi_c) and along
        can_tgt = (np.abs(d[j]) - ed[j] < half) and along
        sure[j] = (d[j] - ed[j] > -half) and (d[j] + ed[j] < half)
        is_ahead[j] = (ds[j] > 0.0) and (ds[j] < ahead)
        if is_ahead[j] and can_corr:
            case[j] = PRECEDING
        if changing:
            if is_ahead[j] and can_tgt:
                case[j] = LANE_FRONT
            if (ds[j] <= 0.0) and (ds[j] > -rear) and can_tgt:
                case[j] = LANE_REAR
                rear_sure[j] = sure[j]
    if changing:
        _shield_nb(case, ds, rear_sure, LANE_REAR, -1.0, length)
    front_sure = np.empty(n, dtype=np.bool_)
    for j in range(n):
        front_sure[j] = is_ahead[j] and sure[j] and case[j] >= 0
    _shield_nb(case, ds, front_sure, -1, 1.0, length)
    return case


@njit(cache=True)
def lane_marks(z, reports, used, road, lane, eps, ego, body, gaps):
    """Cases (i) and (ii) of every vehicle (:func:`lane_cases`) from the perceived states
    ``z`` (n, >= 4) projected on ``lane`` (:func:`project_box`), their offset intervals cut by
    the reported bands first where ``used`` is an (n,) bool array
    (:func:`~safe_rmm.control.lane_reports.report_bands`, ``reports`` (n, n_lanes), ``gaps``
    (n, 3) its excluded arcs), as :func:`~safe_rmm.control.neighbours._lane_marks` did in steps.

    ``road`` the packed road with the error box's projection (pts, cum, offsets, radius: the
    error radius [m] of the bands, corners: :func:`project_box`'s); ``eps`` (4,) the error
    bounds; ``ego`` (:class:`EgoRow`); ``body`` (:class:`Body`).
    """
    pts, cum, offsets, radius, corners = road
    a, b = offsets[lane], offsets[lane + 1]
    p = project_box(z, pts[a:b], cum[a:b], eps[0], eps[1], eps[2], eps[3], corners)
    d, ed = p[1], p[3]
    if used is not None:
        lo, hi = d - ed, d + ed
        xy = np.ascontiguousarray(z[:, :2])
        report_bands(xy, reports, used, lo, hi, lane, pts, cum, offsets, radius, 1.0, gaps)
        d, ed = 0.5 * (lo + hi), 0.5 * (hi - lo)
    return lane_cases(OnLane(p[0], d, ed, p[4], p[5]), ego, body)


@njit(cache=True)
def reported_rows(reports, kind, only):
    """(n,) bool: whose lane reports are used, the vehicles reported on some lane
    (``reports`` (n, n_lanes) band half-widths [m], > 0 somewhere) whose ``kind`` (n,) is
    ``only`` (any kind where ``only`` < 0)."""
    n = reports.shape[0]
    out = np.zeros(n, dtype=np.bool_)
    for j in range(n):
        if only >= 0 and kind[j] != only:
            continue
        for q in range(reports.shape[1]):
            if reports[j, q] > 0.0:
                out[j] = True
                break
    return out


@njit(cache=True)
def reported_forward(x, y, report, lane, theta, pts, cum, offsets):
    """Does every lane that a vehicle at (``x``, ``y``) [m] is reported on (``report``
    (n_lanes,) > 0) run the ego's way there: the ego ``lane`` itself, or a lane whose heading
    at the vehicle's projection is within 90 degrees of the frame heading ``theta`` [rad]
    (``cos(h - theta) > 0``)? ``pts``, ``cum``, ``offsets``: the packed road."""
    for other in range(report.shape[0]):
        if not report[other] > 0.0 or other == lane:
            continue
        h = project_point(x, y, pts, cum, offsets[other], offsets[other + 1])[2]
        if np.cos(h - theta) <= 0.0:
            return False
    return True
