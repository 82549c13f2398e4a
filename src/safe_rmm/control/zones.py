"""Where a crossing's conflict zone begins on a lane, from the bodies' geometry.

``s_e - clr`` (the conflict point less half a body length and width and the clearance) is where
a body on the ego lane stops overlapping the *other lane's centre line point* at the conflict,
not where it stops touching a body travelling that lane: where two lanes approach each other at
a shallow angle (a left turn beside the opposing straight lane, 2.65-3.5 m apart at its start)
a body standing before ``s_e - clr`` can already be hit. :func:`zone_entry` is the last arc
length before the conflict at which a body on the ego lane, inflated by a margin, touches no
body anywhere on the other lane (both aligned with their lanes; rectangles, separating-axis
test).
"""

from __future__ import annotations

import numpy as np

from safe_rmm.sim.road import Road

_CACHE: dict[tuple, tuple] = {}


def _overlap(c1, h1, c2, h2, a1, b1, a2, b2) -> np.ndarray:
    """Do rectangles overlap? Centres ``c1`` (..., 2), ``c2`` (..., 2), headings ``h1``,
    ``h2`` (...) [rad], half-length / half-width (a1, b1), (a2, b2) [m]; broadcast."""
    d = c2 - c1
    u1 = np.stack([np.cos(h1), np.sin(h1)], -1)
    u2 = np.stack([np.cos(h2), np.sin(h2)], -1)
    v1 = np.stack([-u1[..., 1], u1[..., 0]], -1)
    v2 = np.stack([-u2[..., 1], u2[..., 0]], -1)
    out = np.ones(np.broadcast_shapes(d.shape[:-1], u1.shape[:-1], u2.shape[:-1]), dtype=bool)
    for axis in (u1, v1, u2, v2):
        r1 = a1 * np.abs(np.sum(u1 * axis, -1)) + b1 * np.abs(np.sum(v1 * axis, -1))
        r2 = a2 * np.abs(np.sum(u2 * axis, -1)) + b2 * np.abs(np.sum(v2 * axis, -1))
        out &= np.abs(np.sum(d * axis, -1)) <= r1 + r2
    return out


def zone_entry(
    road: Road,
    lane: int,
    other: int,
    s_e: float,
    s_o: float,
    length: float,
    width: float,
    margin: float,
    reach: float = 40.0,
    step: float = 0.1,
) -> float:
    """Last arc length [m] on ``lane`` before ``s_e`` (searched back ``reach`` m every ``step``)
    at which a ``length`` x ``width`` body aligned with the lane and inflated by ``margin`` [m]
    touches no such body (not inflated) on ``other`` within ``reach`` of ``s_o`` (sampled every
    0.25 m). Cached per road and arguments (roads are immutable)."""
    key = (id(road), lane, other, s_e, s_o, length, width, margin, reach, step)
    hit = _CACHE.get(key)
    if hit is not None and hit[0] is road:
        return hit[1]
    ln, lo = road.lanes[lane], road.lanes[other]
    so = np.arange(max(s_o - reach, 0.0), min(s_o + reach, lo.cum_s[-1]), 0.25)
    po, ho = lo.position(so), lo.heading(so)
    s = np.arange(s_e, max(s_e - reach, 0.0), -step)
    pe, he = ln.position(s), ln.heading(s)
    hits = _overlap(
        pe[:, None, :],
        he[:, None],
        po[None, :, :],
        ho[None, :],
        0.5 * length + margin,
        0.5 * width + margin,
        0.5 * length,
        0.5 * width,
    ).any(axis=1)
    free = np.nonzero(~hits)[0]
    out = float(s[free[0]]) if len(free) else float(s[-1])
    _CACHE[key] = (road, out)
    return out
