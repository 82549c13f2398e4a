"""Per-lane constants of a road packed into flat arrays for the numba kernels of ``control``.

:class:`~safe_rmm.sim.road.Road` keeps one :class:`~safe_rmm.sim.road.Lane` object per lane;
the per-tick kernels (planner references, action masks, the fused closed loop) need the same
facts as arrays indexed by lane id. :func:`lane_table` builds them once per road and caches them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from safe_rmm.sim.road import Road


@dataclass(frozen=True)
class LaneTable:
    """Lane facts as arrays; ``L`` lanes, ``K`` interior vertices over all lanes.

    Attributes:
        speed_limit: (L,) legal speed [m/s].
        left, right: (L,) neighbour lane ids for lane changes (-1: none), int64.
        change_lo, change_hi: (L,) interval of ``s`` where lane changes are allowed [m].
        kappa_s, kappa: (K,) arc length [m] and curvature [1/m] of each interior vertex, lane by
            lane (``Lane.cum_s[1:-1]`` and ``Lane.kappa``).
        kappa_off: (L + 1,) lane ``l`` owns entries ``kappa_off[l]:kappa_off[l + 1]``.
    """

    speed_limit: np.ndarray
    left: np.ndarray
    right: np.ndarray
    change_lo: np.ndarray
    change_hi: np.ndarray
    kappa_s: np.ndarray
    kappa: np.ndarray
    kappa_off: np.ndarray


_CACHE: dict[int, tuple[Road, LaneTable]] = {}


def lane_table(road: Road) -> LaneTable:
    """The :class:`LaneTable` of ``road``, built on first use and cached by identity."""
    hit = _CACHE.get(id(road))
    if hit is not None and hit[0] is road:
        return hit[1]
    lanes = road.lanes
    table = LaneTable(
        speed_limit=np.array([ln.speed_limit for ln in lanes], dtype=np.float64),
        left=np.array([ln.left for ln in lanes], dtype=np.int64),
        right=np.array([ln.right for ln in lanes], dtype=np.int64),
        change_lo=np.array([ln.change_range[0] for ln in lanes], dtype=np.float64),
        change_hi=np.array([ln.change_range[1] for ln in lanes], dtype=np.float64),
        kappa_s=np.concatenate([ln.cum_s[1:-1] for ln in lanes]).astype(np.float64),
        kappa=np.concatenate([ln.kappa for ln in lanes]).astype(np.float64),
        kappa_off=np.cumsum([0] + [len(ln.kappa) for ln in lanes]).astype(np.int64),
    )
    if len(_CACHE) > 64:  # roads are few per process; never grow without bound
        _CACHE.clear()
    _CACHE[id(road)] = (road, table)
    return table


@njit(cache=True)
def max_curvature(lane, s0, s1, kappa_s, kappa, kappa_off):
    """Largest curvature [1/m] at the interior vertices of ``lane`` with s in [s0, s1] (0: none).

    The same value as :meth:`safe_rmm.sim.road.Lane.max_curvature` (curvatures are >= 0).
    """
    k = 0.0
    for q in range(kappa_off[lane], kappa_off[lane + 1]):
        if kappa_s[q] >= s0 and kappa_s[q] <= s1 and kappa[q] > k:
            k = kappa[q]
    return k
