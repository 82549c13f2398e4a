"""Case (iii) of the neighbour selection: crossing and merging lanes (module doc of
:mod:`safe_rmm.control.neighbours`).

A vehicle on a lane that crosses or merges with the ego's is a case (iii) neighbour while
neither has passed the conflict point. The ego is *committed* to a conflict
(:func:`~safe_rmm.control.commitment.committed_lanes`) when even full braking can no longer stop
it before the conflict zone; it then hurries through, dropping the constraints of the vehicles
it can clear the zone ahead of (:func:`~safe_rmm.control.commitment.cross_ahead_ok`) and keeping
the others. Between CAVs (``cav_priority``) the lower world index goes first unless the other
CAV reports (V2V) that it is committed; under the coordinated action set the shared intents
reorder them (:mod:`safe_rmm.control.order`, ``priority``). Before a merge the ego may go ahead
of an HDV only with a safe gap (:mod:`safe_rmm.control.merges`); otherwise it waits at the
merge's wait point. Before a crossing, an ego that yields to an HDV it cannot clear the zone
ahead of stops before the zone (``cross_yield``), whose start is the bodies' geometry
(:func:`zone_edge`, :mod:`safe_rmm.control.zones`). Zones of HDV conflicts that overlap on the
ego lane (the near and far lanes of a straight crossing, a runner's box on two lanes) are one
decision (``cross_chain``, :func:`chain_blocks`): a stop for one inside another the ego hurries
through is no stop, so the ego goes ahead of all of them or stops before the first. The
conflicts of each lane are :mod:`safe_rmm.control.road_conflicts`.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from safe_rmm.control.barrier_config import CROSSING, LANE_FRONT, PRECEDING, BarrierConfig
from safe_rmm.control.commitment import committed_lanes, stop_distance
from safe_rmm.control.crossing_kernels import crossing_candidates
from safe_rmm.control.lane_reports import no_gaps
from safe_rmm.control.merges import merge_ahead_ok
from safe_rmm.control.order import goes_first
from safe_rmm.control.road_conflicts import conflict_table, lane_conflicts
from safe_rmm.control.select_kernels import project_box
from safe_rmm.control.selection_inputs import (
    Approach,
    Conflict,
    EgoView,
    Marks,
    Seen,
    SelectContext,
    constants,
    hurry_cap,
)
from safe_rmm.control.zones import zone_entry
from safe_rmm.sim.road import Road
from safe_rmm.sim.world import CAV

_NO_REPORTS = np.zeros((0, 0))


def zone_edge(road: Road, lane: int, c: Conflict, cfg: BarrierConfig) -> float:
    """Where the conflict zone of ``lane`` with ``c.other`` begins on ``lane`` [m].

    ``s_e - clr`` for a merge (``c.wait`` a number); for a crossing (``c.wait`` NaN) with
    ``cfg.cross_yield``, the earlier of that and the last point at which a body touches no body
    on the other lane with ``clearance / 2`` to spare (:func:`~safe_rmm.control.zones.
    zone_entry`: shallow crossings begin before ``s_e - clr``).
    """
    clr = cfg.zone_clear
    if c.wait == c.wait or not cfg.cross_yield:
        return c.s_e - clr
    half = 0.5 * cfg.clearance
    geo = zone_entry(road, lane, c.other, c.s_e, c.s_o, cfg.length, cfg.width, half)
    return min(c.s_e - clr, geo)


def project(road: Road, lane: int, z: np.ndarray, eps, corners: bool = True):
    """(s, d, E_s, E_d, v_along, E_v) of perceived states ``z`` (n, 4) on ``lane``
    (``corners``: :func:`~safe_rmm.control.select_kernels.project_box`'s)."""
    ln = road.lanes[lane]
    e0, e1, e2, e3 = (float(e) for e in eps)
    s, d, es, ed, vt, ev = project_box(
        np.asarray(z, dtype=float), ln.points, ln.cum_s, e0, e1, e2, e3, corners
    )
    return s, d, es, ed, vt, ev


def chain_blocks(zones: dict) -> dict:
    """Group conflict zones ``{key: (lo, hi)}`` (arc lengths on the ego lane [m]) that overlap
    into blocks: a body standing between two of them would touch one. Returns ``{key: (block
    start, block keys)}``."""
    out: dict = {}
    cur: list = []
    cur_hi = -np.inf
    for key, (lo, hi) in sorted(zones.items(), key=lambda kv: kv[1]):
        if cur and lo >= cur_hi:
            _close(cur, zones, out)
            cur = []
        cur.append(key)
        cur_hi = max(cur_hi, hi) if len(cur) > 1 else hi
    if cur:
        _close(cur, zones, out)
    return out


def _close(keys: list, zones: dict, out: dict) -> None:
    start, block = min(zones[k][0] for k in keys), frozenset(keys)
    for k in keys:
        out[k] = (start, block)


def mark_crossings(
    ego: EgoView, seen: Seen, ctx: SelectContext, marks: Marks
) -> tuple[bool, float]:
    """Mark case (iii) vehicles in ``marks.case`` in place (the lane reports of ``marks.used``
    place a vehicle on exactly its reported lanes).

    ``seen.priority``: (n,) intent levels of the CAV-CAV order (:func:`~safe_rmm.control.
    order.goes_first`), or None for the index rule.

    Returns (hurry, stop): hurry is True if the ego should hurry; ``stop`` is the arc length on
    the ego lane it must stop before, or ``inf``: a merge it may not go first at, or (with
    ``cfg.cross_yield``) the zone of a crossing HDV it yields to and cannot clear the zone
    ahead of (:func:`~safe_rmm.control.commitment.cross_ahead_ok`) while it can still stop
    before it (its geometric start, :func:`zone_edge`, with ``commit_margin`` to spare). An ego
    that can still stop asks ``cfg.commit_spare`` [s] to spare of the clearing (``sure``); the
    committed one none (``ahead``): its hurry lags the model, and a go decided with no time to
    spare would turn into a constraint it cannot keep inside the zone.

    With ``cfg.cross_chain`` the zones of the HDVs' conflicts that overlap on the ego lane are
    one block (:func:`chain_blocks`, with the zones of the CAVs it yields to): an ego that can
    no longer stop before the block (or is committed to one of its conflicts) is committed to
    all of them, dropping each HDV it can clear the zone ahead of; before it, one HDV it cannot
    clear ahead of, or one CAV it yields to, stops the ego before the block's start (a stop
    inside a zone it hurries through is no stop).
    """
    road, cfg, vehicle = ctx
    lane, s_i, v_i, (case, _used) = ego.lane, ego.s, ego.v, marks
    if not lane_conflicts(road, lane):
        return False, np.inf
    cands, free = _candidates(ego, seen, ctx, marks)
    if not cands:
        return False, np.inf
    lead = _leaders(ego, seen, ctx, marks)
    room = _exit_room(lead, ctx)
    if room < np.inf:  # a zone it may be stopped inside is no zone it can clear ahead of
        clr = cfg.zone_clear
        cands = [_unless(cd, room >= cd.conflict.s_e + clr) for cd in cands]
    if cfg.clear_follow and lead is not None and any(cd.ahead for cd in cands):
        # nor one it cannot hurry through behind them
        cands = [_unless(cd, not cd.ahead or _hurry_free(ego, lead, cd, ctx)) for cd in cands]
    mine = committed_lanes(road, lane, s_i, v_i, cfg, vehicle)
    reach = s_i + stop_distance(v_i, vehicle) + cfg.commit_margin
    chain, (blocked, held) = _chain(ego, seen, ctx, cands)
    hurry, stop = False, np.inf
    for j, c, a, ahead, sure in cands:
        if not free[j]:
            continue
        o, s_e, s_o, wait = c
        hdv = seen.kind[j] != CAV
        block = chain.get(c) if hdv else None
        if block is not None:
            committed = reach > block[0] or any(k[0] in mine for k in block[1])
        else:
            committed = o in mine
        if committed and ahead:
            hurry = True
            continue
        if not hdv and _cav_first(ego, seen, cfg, j):
            continue  # the ego goes first; CAV j yields
        case[j] = CROSSING
        free[j] = False
        if block is not None:
            if not committed and block[1] in held and reach <= block[0]:
                stop = min(stop, block[0])
            elif wait == wait and s_i < s_e and block[1] in blocked:
                if not merge_ahead_ok(ego, ctx, c, a):
                    stop = min(stop, wait)  # a merge keeps its wait point (committed or not)
        elif wait != wait:
            edge = zone_edge(road, lane, c, cfg)
            if cfg.cross_yield and hdv and reach <= edge and not sure:
                stop = min(stop, edge)
        elif cfg.merge_yield and hdv and s_i < s_e and not merge_ahead_ok(ego, ctx, c, a):
            stop = min(stop, wait)
    return hurry, stop


class _Candidate(NamedTuple):
    """A vehicle that may be a case (iii) neighbour at one conflict of the ego lane."""

    j: int  # its world index
    conflict: Conflict
    approach: Approach  # its worst case
    ahead: bool  # the ego can clear the zone ahead of it (commitment.cross_ahead_ok)
    sure: bool  # and with ``commit_spare`` to spare (the ego that can still stop)


def _unless(cd: _Candidate, ok: bool) -> _Candidate:
    """``cd`` cleared ahead of (both flags) only if ``ok`` too."""
    return cd._replace(ahead=cd.ahead and ok, sure=cd.sure and ok)


def _candidates(
    ego: EgoView, seen: Seen, ctx: SelectContext, marks: Marks
) -> tuple[list[_Candidate], np.ndarray]:
    """Case (iii) candidates, in the order of the marking, and who is still free.

    A candidate is a vehicle without a case yet (``free`` (n,) bool, the ego excluded) whose box
    can be on the conflict's other lane (on exactly its reported lanes where ``marks.used``),
    not robustly travelling it backward, where neither the ego nor it is past the conflict
    point (by ``clr``; a CAV outside the stretch of its lane near the ego's, by its bit in
    ``seen.gaps``, whose box reaches past the stretch is past it) and both are within
    ``cross_range`` of it.
    """
    road, cfg, lane = ctx.road, ctx.barrier, ego.lane
    others, reports, (case, used) = seen.others, seen.reports, marks
    conflicts, ln = lane_conflicts(road, lane), road.lanes[lane]
    free = case < 0
    if 0 <= ego.index < len(free):
        free[ego.index] = False  # (np.arange(n) != ego.index)
    if used is None or reports is None:
        used, reports = np.zeros(len(others), dtype=bool), _NO_REPORTS
    rows = crossing_candidates(
        np.asarray(others, dtype=float),
        free,
        used,
        reports,
        conflict_table(road, lane),
        (road.pts, road.cum, road.offsets),
        (float(ego.s), ego.v, ln.cum_s, ln.kappa, float(ln.speed_limit)),
        constants(cfg).cross,
        no_gaps(len(others)) if seen.gaps is None else seen.gaps,
    )
    cands = [
        _Candidate(int(j), conflicts[int(q)], Approach(a_s, a_v), ok > 0.0, sure > 0.0)
        for j, q, a_s, a_v, ok, sure in rows.tolist()
    ]
    return cands, free


class Leaders(NamedTuple):
    """The vehicles ahead of the ego (case i, the front of case ii) for :func:`_exit_room` and
    :func:`_hurry_free`:
    the nearest end of each one's box along the ego lane ``near`` (k,) [m], its slowest speed
    ``v`` (k,) [m/s], and its case's ellipse weights ``axis`` (k,) [s] and ``v0`` (k,) [m/s]
    (the ego must stay ``axis (v_ego + v0)`` behind it)."""

    near: np.ndarray
    v: np.ndarray
    axis: np.ndarray
    v0: np.ndarray


def _leaders(ego: EgoView, seen: Seen, ctx: SelectContext, marks: Marks) -> Leaders | None:
    """The :class:`Leaders` of the vehicles ahead in ``marks``, or None without one."""
    cfg = ctx.barrier
    ahead = np.flatnonzero((marks.case == PRECEDING) | (marks.case == LANE_FRONT))
    if not len(ahead):
        return None
    z = np.asarray(seen.others, dtype=float)[ahead]
    s, _d, e_s, _e_d, v_t, e_v = project(ctx.road, ego.lane, z, cfg.epsilon, cfg.box_corners)
    params = [cfg.case(int(c)) for c in marks.case[ahead]]
    axis, v0 = np.array([p.a for p in params]), np.array([p.v0 for p in params])
    return Leaders(s - e_s, np.maximum(v_t - e_v, 0.0), axis, v0)


def _exit_room(lead: Leaders | None, ctx: SelectContext) -> float:
    """With ``cfg.clear_exit``: how far along its lane [m] the ego's centre surely gets past
    the vehicles ahead ``lead`` (:func:`_leaders`): each may brake at the hardest any vehicle
    can (``-vehicle.a_min``) from the slowest speed of its error box, from the box's rear end;
    the ego then stops ``vehicle.length + stop_margin`` behind it (as the stopping barrier
    does). ``inf`` without such a vehicle or without the field."""
    cfg, vehicle = ctx.barrier, ctx.vehicle
    if not cfg.clear_exit or lead is None:
        return np.inf
    stop = lead.near + lead.v * lead.v / (2.0 * -vehicle.a_min)
    return float(stop.min()) - (vehicle.length + cfg.stop_margin)


HURRY_STEP = 0.05  # [s] time step of :func:`_hurry_free`'s check of the hurried path


def _hurry_free(ego: EgoView, lead: Leaders, cd: _Candidate, ctx: SelectContext) -> bool:
    """With ``cfg.clear_follow``: can the ego hurry out of ``cd``'s zone (its centre past
    ``s_e + zone_clear``) as :func:`~safe_rmm.control.commitment.cross_ahead_ok` assumes
    (accelerating at ``merge_accel`` to the lane's curve speed and speed limit) without
    entering the ellipse of a vehicle ahead, whose box's nearest end brakes from its slowest
    speed at the hardest any vehicle can (``-vehicle.a_min``)? Its barrier (case i or ii)
    would hold the ego back, and a zone it is held up in is no zone it can clear ahead of the
    other vehicle."""
    cfg, brake = ctx.barrier, -ctx.vehicle.a_min
    exit_end = cd.conflict.s_e + cfg.zone_clear
    limit = hurry_cap(ctx.road.lanes[ego.lane], ego.s, exit_end, cfg)
    s, v, t = float(ego.s), min(float(ego.v), limit), 0.0
    t_stop = lead.v / brake
    while s < exit_end:
        tl = np.minimum(t, t_stop)
        s_lead = lead.near + lead.v * tl - 0.5 * brake * tl * tl
        if ((s_lead - s) < lead.axis * (v + lead.v0)).any():
            return False
        v_next = min(v + cfg.merge_accel * HURRY_STEP, limit)
        s += 0.5 * (v + v_next) * HURRY_STEP
        v, t = v_next, t + HURRY_STEP
    return True


def _cav_first(ego: EgoView, seen: Seen, cfg: BarrierConfig, j: int) -> bool:
    """Does the CAV order let the ego go first at a conflict with CAV ``j`` (j yields)?"""
    commits = seen.commits or {}
    return (
        cfg.cav_priority
        and goes_first(ego.index, j, seen.priority)
        and ego.lane not in commits.get(j, frozenset())
    )


def _chain(
    ego: EgoView, seen: Seen, ctx: SelectContext, cands: list[_Candidate]
) -> tuple[dict, tuple[set, set]]:
    """The blocks of overlapping zones (``cfg.cross_chain``; :func:`chain_blocks` of the zones
    of the HDVs' conflicts and of the CAVs the ego yields to) and (blocked, held): the block
    keys with a vehicle the ego yields to and cannot go first at, for an ego committed to the
    block, and for one that can still stop before it (a crossing HDV it cannot clear the zone
    ahead of with ``commit_spare`` to spare). Without ``cross_chain``: no blocks."""
    road, cfg, lane, kind = ctx.road, ctx.barrier, ego.lane, seen.kind
    if not cfg.cross_chain:
        return {}, (set(), set())
    clr = cfg.zone_clear
    zones = {
        c: (
            c[3] if c[3] == c[3] else zone_edge(road, lane, c, cfg),
            c[1] + clr + _room(ego, ctx, c),
        )
        for j, c, *_ in cands
        if kind[j] != CAV or not _cav_first(ego, seen, cfg, j)
    }
    chain = chain_blocks(zones)
    blocked, held = set(), set()
    for j, c, a, ahead, sure in cands:
        if c not in chain:
            continue
        o, s_e, s_o, wait = c
        if kind[j] == CAV:
            no = hold = not _cav_first(ego, seen, cfg, j)  # it cannot hurry through the block
        elif wait == wait:
            no = cfg.merge_yield and ego.s < s_e
            no = hold = no and not merge_ahead_ok(ego, ctx, c, a)
        else:  # without the time to spare (sure) for an ego that can still stop
            no, hold = cfg.cross_yield and not ahead, cfg.cross_yield and not sure
        if no:
            blocked.add(chain[c][1])
        if hold:
            held.add(chain[c][1])
    return chain, (blocked, held)


def _room(ego: EgoView, ctx: SelectContext, c: Conflict) -> float:
    """With ``cross_chain_stop``: the ego's stopping distance [m] when it leaves the zone of
    ``c``, the room it needs before the next zone: at the speed it leaves it with having
    hurried through it (``cross_chain_hurry``: accelerating at ``merge_accel`` from its speed,
    at most to the lane's speed limit), else at its speed now; 0 without."""
    cfg = ctx.barrier
    if not cfg.cross_chain_stop:
        return 0.0
    if not cfg.cross_chain_hurry:
        return stop_distance(ego.v, ctx.vehicle)
    limit = float(ctx.road.lanes[ego.lane].speed_limit)
    run = max(c.s_e + cfg.zone_clear - ego.s, 0.0)
    v_exit = min(float(np.sqrt(ego.v * ego.v + 2.0 * cfg.merge_accel * run)), limit)
    return stop_distance(max(ego.v, v_exit), ctx.vehicle)
