"""A CAV's V2V "clear of your path" bits, and the arcs they take out of its lane-report band
(``BarrierConfig.clear_bits``).

A CAV's lane report (:mod:`safe_rmm.control.lane_reports`) says which lane it is on, but where
along that lane is still only perceived (the error box, up to ``hypot(eps_x, eps_y)`` = 7.8 m
at the paper's bound). Where its lane runs near another lane, its band therefore reaches into
that lane's corridor, and a CAV on that lane takes it for a vehicle that may stand in its path
(case i) however far from the crossing it truly is. Two CAVs waiting at a crossing of their
lanes then hold each other for good: on the intersection, a CAV turning left from the north
and one going straight from the south both stand short of the box until the episode ends
(episode 4177020438 from 8 s on, with every noise model; 3 of 40 episodes end so).

Each CAV knows its own state exactly, so it can tell the others, one bit per lane ``L``,
whether the foot of its centre on its own lane lies outside the *stretch* of its lane that runs
near ``L`` (:func:`stretch`: the arcs where its centre line comes within :func:`near` of
``L``'s centre line). A CAV told so leaves the stretch out of the band
(:func:`~safe_rmm.control.lane_reports.report_bands`' ``gaps``): the band still contains the
truth, since the bit is exact, and a CAV that is not in the ego's path is no longer taken for
one. The crossing itself stays case (iii) (:mod:`safe_rmm.control.crossings`): the order of the
CAVs decides which one yields, and the yielder keeps its barrier on the other. A CAV that
enters the stretch says so at the next tick, and the others take it back on.
"""

from __future__ import annotations

import numpy as np

from safe_rmm.control.barrier_config import BarrierConfig
from safe_rmm.control.lane_reports import SAMPLE_SLACK
from safe_rmm.sim.road import Road

STEP = 0.25
"""[m] Spacing of the centre-line samples that find a stretch; each end is widened by it."""

_CACHE: dict[tuple[int, int, int, float], tuple] = {}


def near(road: Road, lane: int, other: int, cfg: BarrierConfig) -> float:
    """[m] Distance between the centre lines below which a vehicle on ``lane`` can be taken for
    one in ``other``'s corridor: half ``other``'s width and half a body (the corridor of case
    i), half ``lane``'s width (the widest band of a report on it) and the bands' sampling
    slack."""
    half = 0.5 * (road.lanes[other].width + cfg.width)
    return half + 0.5 * road.lanes[lane].width + SAMPLE_SLACK


def stretch(road: Road, lane: int, other: int, cfg: BarrierConfig) -> tuple[float, float] | None:
    """Arcs ``(lo, hi)`` [m] of ``lane`` whose centre line comes within :func:`near` of
    ``other``'s centre line (the hull of every such arc, widened by :data:`STEP`), or None when
    it never does or the lanes are one (cached per road)."""
    if lane == other:
        return None
    reach = near(road, lane, other, cfg)
    key = (id(road), lane, other, reach)
    hit = _CACHE.get(key)
    if hit is None or hit[0] is not road:
        hit = _CACHE[key] = (road, _stretch(road, lane, other, reach))
    return hit[1]


def _stretch(road: Road, lane: int, other: int, reach: float) -> tuple[float, float] | None:
    ln, ot = road.lanes[lane], road.lanes[other]
    s = np.arange(0.0, ln.cum_s[-1] + STEP, STEP).clip(max=ln.cum_s[-1])
    pts = np.stack([np.interp(s, ln.cum_s, ln.points[:, c]) for c in (0, 1)], axis=1)
    close = _distance_to_polyline(pts, ot.points) < reach
    if not close.any():
        return None
    hits = s[close]
    return float(hits[0] - STEP), float(hits[-1] + STEP)


def _distance_to_polyline(pts: np.ndarray, line: np.ndarray) -> np.ndarray:
    """(m,) Euclidean distance [m] of each point (m, 2) to the polyline ``line`` (k, 2)."""
    a, b = line[:-1], line[1:]
    ab = b - a
    t = np.einsum("mkc,kc->mk", pts[:, None, :] - a[None], ab) / np.einsum("kc,kc->k", ab, ab)
    foot = a[None] + t.clip(0.0, 1.0)[..., None] * ab[None]
    return np.linalg.norm(pts[:, None, :] - foot, axis=2).min(axis=1)


def clear_lanes(
    road: Road, lane: int, s: float, lanes: set[int], cfg: BarrierConfig
) -> frozenset[int]:
    """Those of ``lanes`` whose stretch on ``lane`` a CAV at arc length ``s`` [m] of ``lane`` is
    outside: its V2V bits (exact: from its own state)."""
    out = []
    for other in lanes:
        st = stretch(road, lane, other, cfg)
        if st is not None and not st[0] < s < st[1]:
            out.append(other)
    return frozenset(out)


def clear_gaps(
    road: Road,
    ego_lane: int,
    told: dict[int, tuple[int, frozenset[int]]],
    n: int,
    cfg: BarrierConfig,
) -> np.ndarray:
    """(n, 3) ``gaps`` of :func:`~safe_rmm.control.lane_reports.report_bands` for an ego on
    ``ego_lane``: (lane, lo, hi) for each CAV (``told``: world index -> its lane and its bits)
    that is outside its lane's stretch near ``ego_lane``; lane -1 elsewhere."""
    out = np.full((n, 3), -1.0)
    for j, (lane, clear) in told.items():
        if ego_lane in clear:
            st = stretch(road, lane, ego_lane, cfg)
            if st is not None:
                out[j] = (lane, *st)
    return out
