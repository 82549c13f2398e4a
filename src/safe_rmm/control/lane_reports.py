"""The controller's use of the lane reports: a perceived error box cut by a reported lane band.

The reports themselves are a perception channel (V2V / V2I), made by
:func:`safe_rmm.env.perception.lane_reports` and handed to the controller in
:attr:`safe_rmm.control.base.Scene.lane_reports`: (n, n_lanes) band half-widths [m], 0 where a
vehicle is not reported. :func:`report_bands` intersects a vehicle's lateral interval with the
bands of its reported lanes (:mod:`safe_rmm.control.neighbours` calls it).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from safe_rmm.sim.road import project_points

SAMPLE_SLACK = 0.05
"""[m] What the offsets of a centre line between two samples ``step`` = 1 m apart can lie
beyond theirs: h^2 (kappa_L + kappa_ego) / 8 for curvatures up to 0.2 1/m each (the roads'
sharpest is 0.148 1/m, tests/control/test_lane_reports.py). Frozen into the cached kernel:
after changing it, clear this module's numba cache."""


SOUND_WITHIN = 6.2
"""[m] The bands contain the truth of a vehicle within this of the ego lane's centre line. The
corridor a case reads (:func:`~safe_rmm.control.select_kernels.lane_cases`) reaches half a
lane and half a body past the ego's offset from the lane, 6.15 m at the intersection for an ego
on the centre of the next lane. Farther, the offset of a sampled point is not smooth between
samples: inside a turn, near or past its centre of curvature (6.76 m on the sharpest), the foot
on the ego lane jumps, and where a point projects on an end of the ego lane, it bends. A random
search of 3.3 million cases at the intersection (2026-12-24) found the nearest miss at 6.33 m
(1 mm) and misses up to 1.9 m beyond 7.7 m (``tests/control/test_lane_reports.py``)."""


@njit(cache=True)
def centre_point(pts, cum, s):
    """``Lane.position(s)`` (d = 0) on one packed polyline, with the same arithmetic."""
    n = cum.shape[0]
    k = np.searchsorted(cum, s, side="right") - 1
    k = min(max(k, 0), n - 2)
    seg = cum[k + 1] - cum[k]
    t = (s - cum[k]) / seg
    ex, ey = pts[k + 1, 0] - pts[k, 0], pts[k + 1, 1] - pts[k, 1]
    nx, ny = -(ey / seg), ex / seg
    return pts[k, 0] + t * ex + 0.0 * nx, pts[k, 1] + t * ey + 0.0 * ny


def no_gaps(n: int) -> np.ndarray:
    """(n, 3) ``gaps`` of :func:`report_bands` that exclude nothing."""
    return np.full((n, 3), -1.0)


@njit(cache=True)
def report_bands(xy, reports, used, lo, hi, ego_lane, pts, cum, offsets, radius, step, gaps):
    """Intersect the offset intervals ``[lo, hi]`` (n,) on ``ego_lane`` with reported bands.

    For each used vehicle j and each lane L it is reported on (``reports[j, L] > 0``, the
    band half-width ``h``): the centre line of L is sampled every ``step`` m within
    ``radius + h`` of j's position ``xy[j]`` projected on L (clipped to the lane; the truth is
    within ``radius`` of ``xy[j]`` and within ``h`` of its foot on L), the samples are
    projected on the ego lane, and the band is their offset range widened by ``h`` and
    :data:`SAMPLE_SLACK`. ``gaps`` (n, 3) (lane, lo, hi): where ``gaps[j, 0]`` is L, j's foot on
    L is known to lie outside ``(lo, hi)`` (a CAV's V2V bit,
    :mod:`~safe_rmm.control.clear_bits`), so the samples inside it are dropped
    and ``lo``, ``hi`` themselves are sampled (within the reach) so that the spacing stays at
    most ``step``; ``gaps[j, 0] < 0``: none. An empty intersection (or no sample left) keeps the
    interval. Updates ``lo``, ``hi`` in place. (Arithmetic as numpy's ``arange`` and
    ``Lane.position``, so that results equal the plain numpy form bit for bit.)
    """
    ea, eb = offsets[ego_lane], offsets[ego_lane + 1]
    one = np.empty((1, 2))
    for j in range(xy.shape[0]):
        if not used[j]:
            continue
        b_lo, b_hi = np.inf, -np.inf
        for lane in range(reports.shape[1]):
            half = reports[j, lane]
            if half <= 0.0:
                continue
            a, b = offsets[lane], offsets[lane + 1]
            one[0, 0], one[0, 1] = xy[j, 0], xy[j, 1]
            s_j = project_points(one, pts[a:b], cum[a:b])[0][0]
            reach = radius + half  # the truth's foot on L is this close to xy[j]
            start, stop = s_j - reach, s_j + reach + step
            count = int(np.ceil((stop - start) / step))
            delta = (start + step) - start
            length = cum[b - 1]
            g_lo, g_hi = np.inf, -np.inf
            if gaps[j, 0] == lane:
                g_lo, g_hi = gaps[j, 1], gaps[j, 2]
            samples = np.empty((count + 2, 2))
            kept = 0
            for q in range(count):
                s = start if q == 0 else start + q * delta
                s = min(max(s, 0.0), length)
                if g_lo < s < g_hi:
                    continue
                samples[kept, 0], samples[kept, 1] = centre_point(pts[a:b], cum[a:b], s)
                kept += 1
            for s in (g_lo, g_hi):
                if s_j - reach <= s <= s_j + reach and 0.0 <= s <= length:
                    samples[kept, 0], samples[kept, 1] = centre_point(pts[a:b], cum[a:b], s)
                    kept += 1
            if kept == 0:
                continue
            dd = project_points(samples[:kept], pts[ea:eb], cum[ea:eb])[1]
            b_lo = min(b_lo, dd.min() - half - SAMPLE_SLACK)
            b_hi = max(b_hi, dd.max() + half + SAMPLE_SLACK)
        new_lo, new_hi = max(lo[j], b_lo), min(hi[j], b_hi)
        if new_lo <= new_hi:
            lo[j], hi[j] = new_lo, new_hi
