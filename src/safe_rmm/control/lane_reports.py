"""Lane reports: which lanes each vehicle may occupy, as V2V and V2I messages say.

The paper's CAVs share "location, velocity, acceleration and lane detection (LD)" with their
connected neighbours (Sec. III), and unconnected vehicles are "observed by agent i itself or
shared by other agents or infrastructures". The noise models of SPEC §4 perturb locations and
velocities; a lane report is a separate, discrete channel (a lane id, not a metric position), so
it is taken as correct:

* a vehicle is *centred* on a lane while its centre is within ``CENTRED`` of the lane's centre
  line, and the report then says so (band half-width ``CENTRED``); otherwise it is reported on
  the lane and its neighbour on that side, each with the band of the whole lane (half-width
  ``w/2 + MARGIN``): a lane change, or a vehicle straddling a lane boundary;
* a CAV reports this itself (V2V: its lane and lane-change partner);
* an HDV is map-matched by the roadside unit (V2I) to every lane whose centre line it is on
  (heading within ``HEADING_TOL``). On a shared approach that is every movement of that
  approach: an HDV's intended turn is never assumed.

The robust controller intersects a vehicle's perceived error box with the band of its reported
lanes (:mod:`safe_rmm.control.neighbours`), which removes the lateral ambiguity of ±ε positions
(more than a lane width) without trusting any perceived coordinate more than ε.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from safe_rmm.sim.road import Road, project_points
from safe_rmm.sim.world import CAV

CENTRED = 0.5  # [m] |d| up to which a vehicle is reported centred on its lane
MARGIN = 0.25  # [m] beyond half the lane width for an off-centre report
HEADING_TOL = 0.6  # [rad]


@njit(cache=True)
def _match(xy, psi, lane_of, is_cav, d, partner, pts, cum, offsets, widths, centred, margin, tol):
    """(n, n_lanes) band half-widths [m] (0: not on that lane); ``partner`` (n_lanes, 2) =
    (left, right) lane ids."""
    n, n_lanes = xy.shape[0], widths.shape[0]
    out = np.zeros((n, n_lanes))
    for j in range(n):
        if not is_cav[j]:
            for lane in range(n_lanes):
                a, b = offsets[lane], offsets[lane + 1]
                s, dd, h = project_points(xy[j : j + 1], pts[a:b], cum[a:b])
                dh = (psi[j] - h[0] + np.pi) % (2.0 * np.pi) - np.pi
                if -1.0 <= s[0] <= cum[b - 1] + 1.0 and abs(dd[0]) <= centred and abs(dh) < tol:
                    out[j, lane] = centred
        if abs(d[j]) <= centred:
            out[j, lane_of[j]] = centred
            continue
        out[j, lane_of[j]] = 0.5 * widths[lane_of[j]] + margin
        side = partner[lane_of[j], 0] if d[j] > 0.0 else partner[lane_of[j], 1]
        if side >= 0:
            out[j, side] = 0.5 * widths[side] + margin
        elif abs(d[j]) > 0.5 * widths[lane_of[j]] + margin:
            out[j, :] = 0.0  # off every band of its lane: no report (the box stays whole)
    return out


def lane_reports(world) -> np.ndarray:
    """(n, n_lanes) band half-widths [m] of the lanes each vehicle is reported on (0: not; a
    row of zeros: no report), from the world's truth (module doc)."""
    road: Road = world.road
    partner, widths = _lane_tables(road)
    return _match(
        np.ascontiguousarray(world.state[:, :2]),
        world.state[:, 2].copy(),
        world.lane,
        world.kind == CAV,
        world.d,
        partner,
        road.pts,
        road.cum,
        road.offsets,
        widths,
        CENTRED,
        MARGIN,
        HEADING_TOL,
    )


_TABLES: dict[int, tuple] = {}


def _lane_tables(road: Road) -> tuple[np.ndarray, np.ndarray]:
    """Cached (n_lanes, 2) (left, right) neighbour ids and (n_lanes,) widths of ``road``."""
    hit = _TABLES.get(id(road))
    if hit is None or hit[0] is not road:
        partner = np.array([[ln.left, ln.right] for ln in road.lanes], dtype=np.int64)
        widths = np.array([ln.width for ln in road.lanes], dtype=float)
        hit = _TABLES[id(road)] = (road, partner, widths)
    return hit[1], hit[2]


@njit(cache=True)
def _centre_point(pts, cum, s):
    """``Lane.position(s)`` (d = 0) on one packed polyline, with the same arithmetic."""
    n = cum.shape[0]
    k = np.searchsorted(cum, s, side="right") - 1
    k = min(max(k, 0), n - 2)
    seg = cum[k + 1] - cum[k]
    t = (s - cum[k]) / seg
    ex, ey = pts[k + 1, 0] - pts[k, 0], pts[k + 1, 1] - pts[k, 1]
    nx, ny = -(ey / seg), ex / seg
    return pts[k, 0] + t * ex + 0.0 * nx, pts[k, 1] + t * ey + 0.0 * ny


@njit(cache=True)
def report_bands(xy, reports, used, lo, hi, ego_lane, pts, cum, offsets, radius, step):
    """Intersect the offset intervals ``[lo, hi]`` (n,) on ``ego_lane`` with reported bands.

    For each used vehicle j and each lane L it is reported on (``reports[j, L] > 0``): the
    centre line of L is sampled every ``step`` m within ``radius`` of j's position ``xy[j]``
    projected on L (clipped to the lane), the samples are projected on the ego lane, and the
    band is their offset range widened by ``reports[j, L]``. An empty intersection keeps the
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
            start, stop = s_j - radius, s_j + radius + step
            count = int(np.ceil((stop - start) / step))
            delta = (start + step) - start
            length = cum[b - 1]
            samples = np.empty((count, 2))
            for q in range(count):
                s = start if q == 0 else start + q * delta
                s = min(max(s, 0.0), length)
                samples[q, 0], samples[q, 1] = _centre_point(pts[a:b], cum[a:b], s)
            dd = project_points(samples, pts[ea:eb], cum[ea:eb])[1]
            b_lo = min(b_lo, dd.min() - half)
            b_hi = max(b_hi, dd.max() + half)
        new_lo, new_hi = max(lo[j], b_lo), min(hi[j], b_hi)
        if new_lo <= new_hi:
            lo[j], hi[j] = new_lo, new_hi
