"""numba kernels of case (iii) of the neighbour selection (:mod:`~safe_rmm.control.crossings`).

:func:`crossing_candidates` is the candidate scan of :func:`~safe_rmm.control.crossings.
_candidates` in one compiled pass: the projection of every free vehicle on each conflicting
lane, the tests of the conflicts, and :func:`~safe_rmm.control.commitment.cross_ahead_ok` per
candidate, with the same floating-point operations in the same order as the Python forms, so
that the results are bit-identical (``tests/control/test_crossing_kernels.py``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from safe_rmm.control.select_kernels import corner_spans, pymax, pymin
from safe_rmm.sim.road import project_point


@njit(cache=True)
def max_curvature(cum, kappa, s0, s1):
    """:meth:`safe_rmm.sim.road.Lane.max_curvature`: the largest ``kappa`` (curvature at the
    interior vertices of a lane with arc lengths ``cum``) [1/m] at s in [s0, s1], NaN if one
    of them is NaN (numpy's max), 0.0 if there is none."""
    found, out = False, 0.0
    for q in range(kappa.shape[0]):
        s = cum[q + 1]
        if s >= s0 and s <= s1:
            k = kappa[q]
            if k != k:
                return np.nan
            if not found or k > out:
                found, out = True, k
    return out


@njit(cache=True)
def clear_time_nb(d, v, accel, cap):
    """:func:`safe_rmm.control.commitment.clear_time`: time [s] to cover ``d`` [m] from speed
    ``v`` accelerating at ``accel`` [m/s^2] up to ``cap`` [m/s]."""
    if d <= 0.0:
        return 0.0
    v = pymin(pymax(v, 0.0), cap)
    d_acc = (cap * cap - v * v) / (2.0 * accel)
    if d <= d_acc:
        return (np.sqrt(v * v + 2.0 * accel * d) - v) / accel
    return (cap - v) / accel + (d - d_acc) / cap


@njit(cache=True)
def _project_free(z, free, used, reports, lane, half, road, eps, corners):
    """(4, n) rows (s, E_s, v_along + E_v, on) of the free vehicles on ``lane`` (half width
    ``half`` [m]), computed as :func:`~safe_rmm.control.select_kernels.project_box` does
    (``corners`` as there): arc length and half-width of the box along the lane [m], its
    fastest speed along it [m/s], and 1.0 where its box can be on the lane (on exactly its
    reported lanes where ``used``) and not robustly travelling it backward. Columns of
    vehicles not free are 0."""
    pts, cum, offsets = road
    a, b = offsets[lane], offsets[lane + 1]
    n = z.shape[0]
    out = np.zeros((4, n))
    for j in range(n):
        if not free[j]:
            continue
        s, d, h = project_point(z[j, 0], z[j, 1], pts, cum, a, b)
        ch, sh = np.cos(h), np.sin(h)
        c, sn = np.abs(ch), np.abs(sh)
        es, ed = c * eps[0] + sn * eps[1], sn * eps[0] + c * eps[1]
        if corners:
            es, ed = corner_spans(z[j, 0], z[j, 1], s, d, es, ed, eps[0], eps[1], pts, cum, a, b)
        vt, ev = ch * z[j, 2] + sh * z[j, 3], c * eps[2] + sn * eps[3]
        on = reports[j, lane] > 0.0 if used[j] else np.abs(d) - ed < half
        out[0, j], out[1, j], out[2, j] = s, es, vt + ev
        out[3, j] = 1.0 if on and vt + ev >= 0.0 else 0.0
    return out


@njit(cache=True)
def _ahead_ok(s_e, s_o, a_s, a_v, ego, cfg):
    """:func:`safe_rmm.control.commitment.cross_ahead_ok` of one candidate (arguments as in
    :func:`crossing_candidates`) with no time to spare and with ``commit_spare``: (ok, sure)."""
    s_i, v_i, ego_cum, kappa, limit = ego
    _eps, clr, _range, accel, lat, _corners, spare = cfg
    if a_s >= s_o - clr:
        return False, False
    t_other = (s_o - clr - a_s) / a_v if a_v > 0.0 else np.inf
    if t_other <= 0.0:
        return False, False
    k = max_curvature(ego_cum, kappa, s_i - 2.0, s_e + clr)
    cap = pymin(limit, np.sqrt(lat / k) if k > 1e-6 else np.inf)
    t_clear = clear_time_nb(s_e + clr - s_i, v_i, accel, cap)
    return t_clear < t_other, t_clear + spare < t_other


@njit(cache=True)
def crossing_candidates(z, free, used, reports, table, road, ego, cfg, gaps):
    """Case (iii) candidates (:func:`safe_rmm.control.crossings._candidates`), in its order:
    by other lane (sorted), by conflict, by world index.

    ``z`` (n, >= 4) perceived (x, y, vx, vy); ``free`` (n,) bool who has no case yet (the ego
    excluded); ``used`` (n,) bool whose lane reports ``reports`` (n, n_lanes) place them;
    ``table`` the ego lane's conflicts (other (k,) int64, s_e, s_o (k,) [m], the sorted other
    lanes (m,) int64, their widths (m,) [m]); ``road`` the packed road (pts, cum, offsets);
    ``ego`` (s [m], v [m/s], its lane's cum_s, kappa, speed limit [m/s]); ``cfg`` (eps (4,),
    clr, cross_range [m], merge_accel [m/s^2], merge_lat_accel [m/s^2], corners: the box's
    projection as :func:`~safe_rmm.control.select_kernels.project_box`'s, commit_spare [s]);
    ``gaps`` (n, 3) (lane, lo, hi): arcs of its lane where a CAV is not
    (:mod:`~safe_rmm.control.clear_bits`; lane -1: none): a box whose rear end lies in the gap
    and whose front end beyond it is that of a vehicle past ``hi``.

    Returns (c, 6): world index, conflict index, the approach (s [m], v [m/s]), 1.0 where the
    ego can clear the zone ahead of it (:func:`~safe_rmm.control.commitment.cross_ahead_ok`),
    else 0.0, and the same with ``commit_spare`` to spare.
    """
    other, s_e, s_o, lanes, widths = table
    s_i = ego[0]
    eps, clr, cross_range = cfg[0], cfg[1], cfg[2]
    n, k = z.shape[0], other.shape[0]
    out = np.empty((n * k, 6))
    count = 0
    for m in range(lanes.shape[0]):
        lane = lanes[m]
        near = False
        for q in range(k):
            near = near or (
                other[q] == lane and not (s_i > s_e[q] + clr or s_e[q] - s_i > cross_range)
            )
        if not near:
            continue
        p = _project_free(z, free, used, reports, lane, 0.5 * widths[m], road, eps, cfg[5])
        for q in range(k):
            if other[q] != lane or s_i > s_e[q] + clr or s_e[q] - s_i > cross_range:
                continue
            for j in range(n):
                s, es = p[0, j], p[1, j]
                rear = s - es
                if gaps[j, 0] == lane and gaps[j, 1] < rear < gaps[j, 2] <= s + es:
                    rear = gaps[j, 2]
                if p[3, j] == 0.0 or not (rear <= s_o[q] + clr and s_o[q] - s < cross_range):
                    continue
                out[count, 0], out[count, 1], out[count, 2] = j, q, s + es
                out[count, 3] = p[2, j]
                ok, sure = _ahead_ok(s_e[q], s_o[q], s + es, p[2, j], ego, cfg)
                out[count, 4] = 1.0 if ok else 0.0
                out[count, 5] = 1.0 if sure else 0.0
                count += 1
    return out[:count]
