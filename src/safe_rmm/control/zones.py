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
from numba import njit

from safe_rmm.sim.collision import rect_overlap
from safe_rmm.sim.road import Road

_CACHE: dict[tuple, tuple] = {}


@njit(cache=True)
def first_free(pe, he, po, ho, la, wa, lb, wb) -> int:
    """Index of the first body (centres ``pe`` (m, 2), headings ``he`` (m,) [rad], length ``la``
    and width ``wa`` [m]) that touches none of the bodies ``po`` (k, 2), ``ho`` (k,), ``lb`` x
    ``wb`` (separating-axis test, :func:`~safe_rmm.sim.collision.rect_overlap`), or -1."""
    for i in range(pe.shape[0]):
        hit = False
        for j in range(po.shape[0]):
            if rect_overlap(pe[i, 0], pe[i, 1], he[i], la, wa, po[j, 0], po[j, 1], ho[j], lb, wb):
                hit = True
                break
        if not hit:
            return i
    return -1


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
    0.25 m), or the farthest sample when every one touches. Cached per road and arguments
    (roads are immutable)."""
    key = (id(road), lane, other, s_e, s_o, length, width, margin, reach, step)
    hit = _CACHE.get(key)
    if hit is not None and hit[0] is road:
        return hit[1]
    ln, lo = road.lanes[lane], road.lanes[other]
    so = np.arange(max(s_o - reach, 0.0), min(s_o + reach, lo.cum_s[-1]), 0.25)
    po, ho = lo.position(so), lo.heading(so)
    s = np.arange(s_e, max(s_e - reach, 0.0), -step)
    pe, he = ln.position(s), ln.heading(s)
    k = first_free(pe, he, po, ho, length + 2.0 * margin, width + 2.0 * margin, length, width)
    out = float(s[k])
    _CACHE[key] = (road, out)
    return out
