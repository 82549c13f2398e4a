"""Diverges: lanes that leave one approach together, and the vehicles on them an ego follows.

At the intersection each approach lane carries two movements from one start point (a straight
and a turn): two lanes with a shared first stretch that then split. Before the split a vehicle
on the other movement is on the ego lane too (case i, :mod:`~safe_rmm.control.neighbours`).
After it the lane band of case (i) (the ego lane widened by half a body) lets it go while its
centre is half a lane and half a body from the ego lane's centre line, but on the curve the two
bodies are not parallel: a vehicle standing just past the split on the straight lane is hit by
an ego turning from behind it although its centre is outside the band (episode 4177020438:
CAV 1 stopped 2.63 m off the left turn's centre line, CAV 2 turning behind it overlaps it at
centre offsets up to about 3 m).

A diverge is not a conflict (nobody crosses anybody's path), so case (iii) does not see it
either. Here (``BarrierConfig.diverge_follow``) a vehicle reported (V2V / V2I) on a lane that
diverges from the ego lane, ahead of the ego on the ego lane and possibly (within the position
error radius) before the point where that lane's centre line is :data:`~safe_rmm.control.merges.
MERGE_APART` from the ego lane's (beyond which two bodies cannot touch whatever their headings,
:func:`lane_diverges`), is a case (i) vehicle: the ego follows it until it is surely that far
from the ego lane.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from safe_rmm.control.barrier_config import PRECEDING
from safe_rmm.control.merges import MERGE_APART
from safe_rmm.control.selection_inputs import EgoView, Marks, Seen, SelectContext, constants
from safe_rmm.sim.road import Road, nearest_segment

SAME_START = 1e-6  # [m] two lanes whose first points are this close leave one approach
STEP = 0.25  # [m] sampling step along a diverging lane's centre line


class Diverge(NamedTuple):
    """A lane that leaves the ego lane's approach with it."""

    other: int  # the diverging lane
    apart: float  # arc length on ``other`` from which its centre line stays at least
    # MERGE_APART from the ego lane's [m]


_CACHE: dict[tuple[int, int], tuple[Road, tuple[Diverge, ...]]] = {}
_TABLES: dict[tuple[int, int], tuple[Road, np.ndarray]] = {}


def lane_diverges(road: Road, lane: int) -> tuple[Diverge, ...]:
    """The lanes that share ``lane``'s start point and split from it (cached; roads are
    immutable): each with the arc length past the last of its centre points (sampled every
    :data:`STEP` m) closer than ``MERGE_APART`` to ``lane``'s centre line."""
    key = (id(road), lane)
    hit = _CACHE.get(key)
    if hit is None or hit[0] is not road:
        start = road.lanes[lane].points[0]
        out = tuple(
            Diverge(o, _apart(road, lane, o))
            for o, ln in enumerate(road.lanes)
            if o != lane and float(np.hypot(*(ln.points[0] - start))) <= SAME_START
        )
        hit = _CACHE[key] = (road, out)
    return hit[1]


def _apart(road: Road, lane: int, other: int) -> float:
    """Arc length on ``other`` past its last centre sample within MERGE_APART of ``lane``."""
    ln = road.lanes[other]
    s = np.arange(0.0, float(ln.cum_s[-1]) + STEP, STEP)
    _, d = road.lanes[lane].to_frenet(ln.position(np.minimum(s, ln.cum_s[-1])))
    close = np.nonzero(np.abs(d) < MERGE_APART)[0]
    return float(s[close[-1]] + STEP) if len(close) else 0.0


def mark_diverges(ego: EgoView, seen: Seen, ctx: SelectContext, marks: Marks) -> None:
    """Mark as ``PRECEDING`` (in ``marks.case``, in place) every unmarked vehicle whose used
    lane report (``marks.used``) puts it on a lane diverging from the ego lane, whose perceived
    arc length on the ego lane is ahead of the ego within ``ahead_range``, and whose perceived
    arc length on the diverging lane, less the position error radius, is before that lane's
    ``apart`` point (module doc)."""
    case, used = marks
    if used is None or seen.reports is None:
        return
    table = diverge_table(ctx.road, ego.lane)
    if not len(table):
        return
    free = used & (case < 0)
    if 0 <= ego.index < len(free):
        free[ego.index] = False
    road, cfg = ctx.road, ctx.barrier
    limits = (float(constants(cfg).radius), float(cfg.ahead_range))
    packed = (road.pts, road.cum, road.offsets)
    xy = np.ascontiguousarray(np.asarray(seen.others, dtype=float)[:, :2])
    _mark(xy, seen.reports, free, table, (int(ego.lane), float(ego.s)), packed, limits, case)


def diverge_table(road: Road, lane: int) -> np.ndarray:
    """(k, 2) :func:`lane_diverges` as an array: each diverging lane and its ``apart`` [m]."""
    key = (id(road), lane)
    hit = _TABLES.get(key)
    if hit is None or hit[0] is not road:
        table = np.array([(d.other, d.apart) for d in lane_diverges(road, lane)], dtype=float)
        hit = _TABLES[key] = (road, table.reshape(-1, 2))
    return hit[1]


@njit(cache=True)
def _mark(xy, reports, free, table, ego, road, limits, case):
    """The marking of :func:`mark_diverges` for perceived positions ``xy`` (n, 2), lane reports
    (n, n_lanes), the still unmarked ``free`` (n,) (updated), ``table`` of
    :func:`diverge_table`, ``ego`` = (lane, arc length [m]), the packed ``road`` = (pts, cum,
    offsets), ``limits`` = (position error radius, ahead range) [m]."""
    pts, cum, offsets = road
    lane, s_ego = ego
    radius, ahead = limits
    a, b = offsets[lane], offsets[lane + 1]
    for q in range(table.shape[0]):
        o, apart = int(table[q, 0]), table[q, 1]
        a_o, b_o = offsets[o], offsets[o + 1]
        for j in range(xy.shape[0]):
            if not free[j] or not reports[j, o] > 0.0:
                continue
            s_o = nearest_segment(xy[j, 0], xy[j, 1], pts, cum, a_o, b_o)[0]
            ds = nearest_segment(xy[j, 0], xy[j, 1], pts, cum, a, b)[0] - s_ego
            if s_o - radius < apart and ds > 0.0 and ds < ahead:
                case[j] = PRECEDING
                free[j] = False
