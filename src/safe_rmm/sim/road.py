"""Roads: lanes with centre-line polylines, Frenet (s, d) conversion, neighbours, conflict points.

A lane is a directed polyline (its centre line). ``s`` is the arc length along it [m] and ``d`` the
signed lateral offset [m], positive to the left of the direction of travel. At an intersection
every movement (approach lane + turn + exit lane) is one lane, so a vehicle follows one lane from
spawn to destination; conflict points are where two lanes cross or merge.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numba import njit


@dataclass(frozen=True)
class Lane:
    """One directed lane.

    Attributes:
        id: index in ``Road.lanes``.
        points: centre line, shape (n, 2) [m].
        width: lane width [m].
        speed_limit: legal speed [m/s].
        left, right: ids of the neighbour lanes a vehicle may change into (-1: none).
        change_range: (s0, s1) interval of ``s`` where lane changes are allowed [m].
        name: human-readable label (``"S0-straight"``).
    """

    id: int
    points: np.ndarray
    width: float
    speed_limit: float
    left: int = -1
    right: int = -1
    change_range: tuple[float, float] = (0.0, np.inf)
    name: str = ""
    cum_s: np.ndarray = field(init=False, repr=False)
    kappa: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        seg = np.linalg.norm(np.diff(self.points, axis=0), axis=1)
        object.__setattr__(self, "cum_s", np.concatenate([[0.0], np.cumsum(seg)]))
        heading = np.unwrap(np.arctan2(*np.diff(self.points, axis=0).T[::-1]))
        kappa = np.abs(np.diff(heading)) / (0.5 * (seg[1:] + seg[:-1]))
        object.__setattr__(self, "kappa", kappa)  # curvature at interior vertices [1/m]

    def max_curvature(self, s0: float, s1: float) -> float:
        """Largest curvature [1/m] at the vertices with s in [s0, s1]."""
        s_mid = self.cum_s[1:-1]
        sel = (s_mid >= s0) & (s_mid <= s1)
        return float(self.kappa[sel].max()) if sel.any() else 0.0

    @property
    def length(self) -> float:
        return float(self.cum_s[-1])

    def position(self, s: np.ndarray | float, d: np.ndarray | float = 0.0) -> np.ndarray:
        """Cartesian point(s) at arc length ``s`` and offset ``d``; shape (..., 2)."""
        s = np.asarray(s, dtype=float)
        d = np.asarray(d, dtype=float)
        k = np.clip(np.searchsorted(self.cum_s, s, side="right") - 1, 0, len(self.cum_s) - 2)
        p0, p1 = self.points[k], self.points[k + 1]
        seg = self.cum_s[k + 1] - self.cum_s[k]
        t = (s - self.cum_s[k])[..., None] / seg[..., None]
        tangent = (p1 - p0) / seg[..., None]
        normal = np.stack([-tangent[..., 1], tangent[..., 0]], axis=-1)
        return p0 + t * (p1 - p0) + d[..., None] * normal

    def heading(self, s: np.ndarray | float) -> np.ndarray:
        """Direction of travel at ``s`` [rad]."""
        s = np.asarray(s, dtype=float)
        k = np.clip(np.searchsorted(self.cum_s, s, side="right") - 1, 0, len(self.cum_s) - 2)
        dp = self.points[k + 1] - self.points[k]
        return np.arctan2(dp[..., 1], dp[..., 0])

    def to_frenet(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project points ``xy`` (..., 2) onto the lane: returns (s, d), each shape (...)."""
        xy = np.asarray(xy, dtype=float)
        flat = xy.reshape(-1, 2)
        s, d, _ = project_points(flat, self.points, self.cum_s)
        return s.reshape(xy.shape[:-1]), d.reshape(xy.shape[:-1])


@dataclass(frozen=True)
class ConflictPoint:
    """Where lanes ``lane_a`` and ``lane_b`` cross or merge, at arc lengths ``s_a``, ``s_b``."""

    lane_a: int
    lane_b: int
    s_a: float
    s_b: float
    xy: tuple[float, float]
    kind: str  # "cross" or "merge"


@dataclass(frozen=True)
class Road:
    """A set of lanes with their conflict points, and packed arrays for the numba kernels."""

    lanes: tuple[Lane, ...]
    conflicts: tuple[ConflictPoint, ...] = ()
    pts: np.ndarray = field(init=False, repr=False)
    cum: np.ndarray = field(init=False, repr=False)
    offsets: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        offsets = np.cumsum([0] + [len(ln.points) for ln in self.lanes])
        object.__setattr__(self, "pts", np.concatenate([ln.points for ln in self.lanes]))
        object.__setattr__(self, "cum", np.concatenate([ln.cum_s for ln in self.lanes]))
        object.__setattr__(self, "offsets", offsets.astype(np.int64))

    def conflicts_of(self, lane: int) -> list[tuple[int, float, float]]:
        """Conflict points on ``lane`` as (other lane, s on this lane, s on the other)."""
        out = []
        for c in self.conflicts:
            if c.lane_a == lane:
                out.append((c.lane_b, c.s_a, c.s_b))
            elif c.lane_b == lane:
                out.append((c.lane_a, c.s_b, c.s_a))
        return out

    def bounds(self, margin: float = 5.0) -> tuple[float, float, float, float]:
        """(xmin, xmax, ymin, ymax) of all centre lines plus ``margin`` [m]."""
        lo, hi = self.pts.min(axis=0) - margin, self.pts.max(axis=0) + margin
        return float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1])


@njit(cache=True, inline="always")
def nearest_segment(x, y, pts, cum, a, b):
    """Nearest-segment projection of the point (x, y) on the polyline ``pts[a:b]`` (with its arc
    lengths ``cum[a:b]``) -> (s, d, k): arc length and signed offset [m] of the point, and the
    index ``k`` into ``pts`` of the segment's first vertex (NaN, NaN, -1 where no segment is
    nearer than 1e300). Interior segments clamp the foot point; the first and last extrapolate.
    """
    best, s_out, d_out, k_out = 1e300, np.nan, np.nan, -1
    for k in range(a, b - 1):
        ex, ey = pts[k + 1, 0] - pts[k, 0], pts[k + 1, 1] - pts[k, 1]
        seg = cum[k + 1] - cum[k]
        rx, ry = x - pts[k, 0], y - pts[k, 1]
        t = (rx * ex + ry * ey) / (seg * seg)
        first, last = k == a, k == b - 2
        tc = t
        if (tc < 0.0 and not first) or (tc > 1.0 and not last):
            tc = min(max(tc, 0.0), 1.0)  # interior segments: clamp; ends: extrapolate
        px, py = rx - tc * ex, ry - tc * ey
        dist = px * px + py * py
        if dist < best:
            best = dist
            s_out = cum[k] + tc * seg
            d_out = (ex * ry - ey * rx) / seg
            k_out = k
    return s_out, d_out, k_out


@njit(cache=True)
def segment_heading(pts, k):
    """Direction [rad] of the segment from ``pts[k]`` to ``pts[k + 1]`` (NaN for k < 0)."""
    if k < 0:
        return np.nan
    return np.arctan2(pts[k + 1, 1] - pts[k, 1], pts[k + 1, 0] - pts[k, 0])


@njit(cache=True)
def project_point(x, y, pts, cum, a, b):
    """:func:`nearest_segment` with the segment's heading: (s, d, heading)."""
    s, d, k = nearest_segment(x, y, pts, cum, a, b)
    return s, d, segment_heading(pts, k)


@njit(cache=True)
def project_points(xy, pts, cum):
    """Nearest-segment projection of points (m, 2) on one polyline -> (s, d, heading), each (m,)."""
    m = xy.shape[0]
    s_out, d_out, h_out = np.empty(m), np.empty(m), np.empty(m)
    for q in range(m):
        s_out[q], d_out[q], h_out[q] = project_point(xy[q, 0], xy[q, 1], pts, cum, 0, pts.shape[0])
    return s_out, d_out, h_out


@njit(cache=True)
def project_on_lanes(xy, lane_ids, pts, cum, offsets):
    """Project each point ``xy[q]`` on lane ``lane_ids[q]`` -> (s, d, heading), each (m,)."""
    m = xy.shape[0]
    s_out, d_out, h_out = np.empty(m), np.empty(m), np.empty(m)
    for q in range(m):
        a, b = offsets[lane_ids[q]], offsets[lane_ids[q] + 1]
        s_out[q], d_out[q], h_out[q] = project_point(xy[q, 0], xy[q, 1], pts, cum, a, b)
    return s_out, d_out, h_out


@njit(cache=True, inline="always")
def lane_point(lane, s, d, pts, cum, offsets):
    """Point at (s, d) on ``lane`` of the packed road, and the lane heading there."""
    a, b = offsets[lane], offsets[lane + 1]
    k = a
    while k < b - 2 and cum[k + 1] <= s:
        k += 1
    ex, ey = pts[k + 1, 0] - pts[k, 0], pts[k + 1, 1] - pts[k, 1]
    seg = cum[k + 1] - cum[k]
    t = (s - cum[k]) / seg
    tx, ty = ex / seg, ey / seg
    return pts[k, 0] + t * ex - d * ty, pts[k, 1] + t * ey + d * tx, np.arctan2(ey, ex)


def _shared_prefix(a: Lane, b: Lane, tol: float = 0.3, step: float = 0.5) -> float:
    """Arc length along ``a`` over which ``a`` starts on top of ``b`` (a common approach) [m]."""
    s = np.arange(0.0, a.length, step)
    _, d = b.to_frenet(a.position(s))
    apart = np.nonzero(np.abs(d) > tol)[0]
    return float(s[apart[0]]) if len(apart) else a.length


def _crossings(a: Lane, b: Lane) -> list[tuple[float, float, tuple[float, float]]]:
    """Transversal intersections of two polylines: (s_a, s_b, xy) each."""
    out = []
    pa, pb = a.points, b.points
    for i in range(len(pa) - 1):
        p, r = pa[i], pa[i + 1] - pa[i]
        q, sv = pb[:-1], np.diff(pb, axis=0)
        denom = r[0] * sv[:, 1] - r[1] * sv[:, 0]
        ok = np.abs(denom) > 1e-9
        qp = q - p
        t = np.where(ok, (qp[:, 0] * sv[:, 1] - qp[:, 1] * sv[:, 0]) / np.where(ok, denom, 1), -1)
        u = np.where(ok, (qp[:, 0] * r[1] - qp[:, 1] * r[0]) / np.where(ok, denom, 1), -1)
        for j in np.nonzero(ok & (t >= 0) & (t < 1) & (u >= 0) & (u < 1))[0]:
            xy = p + t[j] * r
            out.append(
                (
                    a.cum_s[i] + t[j] * np.linalg.norm(r),
                    b.cum_s[j] + u[j] * np.linalg.norm(sv[j]),
                    (float(xy[0]), float(xy[1])),
                )
            )
    return out


def find_conflicts(lanes: tuple[Lane, ...], tol: float = 0.3) -> tuple[ConflictPoint, ...]:
    """Crossing and merging points between every pair of lanes (shared approaches excluded)."""
    found = []
    for ia, a in enumerate(lanes):
        for b in lanes[ia + 1 :]:
            skip_a = _shared_prefix(a, b, tol)
            if skip_a >= a.length:
                continue  # coincident lanes (same path)
            merge = _merge_point(a, b, tol)
            for s_a, s_b, xy in _crossings(a, b):
                if s_a > skip_a + 0.5 and (merge is None or s_a < merge[0] - 0.5):
                    found.append(ConflictPoint(a.id, b.id, float(s_a), float(s_b), xy, "cross"))
            if merge is not None:
                xy = tuple(float(v) for v in a.position(merge[0]))
                found.append(ConflictPoint(a.id, b.id, merge[0], merge[1], xy, "merge"))
    return tuple(found)


def _merge_point(a: Lane, b: Lane, tol: float) -> tuple[float, float] | None:
    """Where ``a`` joins ``b`` for good (both end together), as (s_a, s_b); else None."""
    if np.linalg.norm(a.points[-1] - b.points[-1]) > tol:
        return None
    s = np.arange(0.0, a.length, 0.25)
    sb, d = b.to_frenet(a.position(s))
    apart = np.nonzero(np.abs(d) > tol)[0]
    if len(apart) == 0:
        return None
    k = min(apart[-1] + 1, len(s) - 1)
    return float(s[k]), float(sb[k])
