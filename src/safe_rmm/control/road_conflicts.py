"""The conflicts of each lane of a road, computed once per road: for the case (iii)
selection (:mod:`safe_rmm.control.crossings`) as records, for its compiled candidate scan
(:mod:`safe_rmm.control.crossing_kernels`) as arrays, and for the observation
(:mod:`safe_rmm.env.conflicts`).
"""

from __future__ import annotations

import numpy as np

from safe_rmm.control.merges import merge_wait
from safe_rmm.control.selection_inputs import Conflict
from safe_rmm.sim.road import Road

_CACHE: dict[tuple[int, int], tuple] = {}


def lane_conflicts(road: Road, lane: int) -> tuple[Conflict, ...]:
    """Cached conflicts of ``lane`` (roads are immutable).

    Each is (other lane, s on this lane, s on the other, s_wait): ``s_wait`` is NaN for a
    crossing; for a merge it is the last arc length on this lane whose centre is at least
    ``merges.MERGE_APART`` from the other lane's centre line (where a yielding ego waits).
    """
    return _cached(road, lane)[1]


def conflict_table(road: Road, lane: int) -> tuple:
    """The conflicts of ``lane`` as arrays for :func:`~safe_rmm.control.crossing_kernels.
    crossing_candidates` (cached): other lane (k,) int64, s_e, s_o (k,) [m], the sorted other
    lanes (m,) int64 and their widths (m,) [m]."""
    return _cached(road, lane)[2]


def _cached(road: Road, lane: int) -> tuple:
    """(road, conflicts, table) of ``lane``, computed once per road."""
    key = (id(road), lane)
    hit = _CACHE.get(key)
    if hit is None or hit[0] is not road:
        kinds = [c.kind for c in road.conflicts if lane in (c.lane_a, c.lane_b)]
        out = tuple(
            Conflict(o, s_e, s_o, merge_wait(road, lane, o, s_e) if kind == "merge" else np.nan)
            for (o, s_e, s_o), kind in zip(road.conflicts_of(lane), kinds, strict=True)
        )
        lanes = np.array(sorted({c.other for c in out}), dtype=np.int64)
        table = (
            np.array([c.other for c in out], dtype=np.int64),
            np.array([c.s_e for c in out], dtype=float),
            np.array([c.s_o for c in out], dtype=float),
            lanes,
            np.array([road.lanes[int(o)].width for o in lanes], dtype=float),
        )
        hit = _CACHE[key] = (road, out, table)
    return hit
