"""Commitment at a conflict of case (iii) (:mod:`safe_rmm.control.crossings`): how far a
vehicle needs to stop (:func:`stop_distance`), the conflicts it can no longer stop before
(:func:`committed_lanes`), and whether a committed ego can clear the zone ahead of another
vehicle in the worst case (:func:`cross_ahead_ok`, with :func:`clear_time`).
"""

from __future__ import annotations

import numpy as np

from safe_rmm.control.barrier_config import BarrierConfig
from safe_rmm.control.road_conflicts import lane_conflicts
from safe_rmm.control.selection_inputs import (
    Approach,
    Conflict,
    EgoView,
    SelectContext,
    hurry_cap,
)
from safe_rmm.sim.dynamics import VehicleConfig
from safe_rmm.sim.road import Road


def stop_distance(v: float, vehicle: VehicleConfig, delay: float = 0.05) -> float:
    """Distance [m] to stop from ``v`` at full braking after the actuator lag and ``delay``."""
    return v * v / (2.0 * -vehicle.a_min) + v * (vehicle.accel_lag + delay)


def committed_lanes(
    road: Road, lane: int, s: float, v: float, cfg: BarrierConfig, vehicle: VehicleConfig
) -> frozenset[int]:
    """Lanes whose conflict with ``lane`` a vehicle at (s, v) can no longer yield to.

    Committed means that even full braking cannot stop the body before the conflict zone:
    ``s_e - clr`` for a crossing; for a merge, with ``cfg.merge_commit``, its wait point (the
    last point where the lanes are apart: on converging lanes the bodies touch before
    ``s_e - clr``, so a vehicle standing past the wait point is in the other's path and cannot
    yield any more). Short of that, the crossing constraint stays: when it cannot be met the
    fallback brakes in lane, which stops before the zone (a late yield beats a blind hurry).
    """
    clr = cfg.zone_clear
    reach = s + stop_distance(v, vehicle) + cfg.commit_margin
    return frozenset(
        o
        for o, s_e, _, w in lane_conflicts(road, lane)
        if s <= s_e + clr and reach > (w if cfg.merge_commit and w == w else s_e - clr)
    )


def clear_time(d: float, v: float, accel: float, cap: float) -> float:
    """Time [s] to cover ``d`` [m] from speed ``v`` accelerating at ``accel`` up to ``cap``."""
    if d <= 0.0:
        return 0.0
    v = min(max(v, 0.0), cap)
    d_acc = (cap * cap - v * v) / (2.0 * accel)
    if d <= d_acc:
        return (np.sqrt(v * v + 2.0 * accel * d) - v) / accel
    return (cap - v) / accel + (d - d_acc) / cap


def cross_ahead_ok(
    ego: EgoView, ctx: SelectContext, c: Conflict, other: Approach, spare: float = 0.0
) -> bool:
    """May an ego committed to the crossing ``c`` drop the other vehicle's constraint and hurry?

    Only if it leaves the conflict zone (``s_e + clr`` on its lane, ``clr`` half a body length
    and width plus the clearance) before the other can enter it (``s_o - clr`` on its own lane)
    in the worst case: the other from the end of its error box nearest the conflict,
    ``other.s`` [m], at its fastest perceived speed ``other.v`` [m/s], kept constant (it does
    not react: a red-light runner; one whose box reaches into the zone already is never
    cleared ahead of, even standing); the ego from (``ego.s``, ``ego.v``) accelerating at
    ``merge_accel`` up to the lane's curve speed (``merge_lat_accel``) and speed limit, with
    ``spare`` [s] to spare (``cfg.commit_spare`` for the ego that can still stop before it).
    Otherwise the constraint stays although the ego is committed: hurrying blindly into the
    other's path is no way out; with it the CBF keeps the separation it can, and the fallback
    brakes in lane (a late yield beats a blind hurry). This matters when the ego committed at
    speed and was then held up short of the zone (by another conflict or the vehicle ahead): a
    slow ego cannot clear ahead of a fast one. (:func:`~safe_rmm.control.crossings.
    mark_crossings` evaluates it compiled, in :func:`~safe_rmm.control.crossing_kernels.
    crossing_candidates`.)
    """
    cfg = ctx.barrier
    clr = cfg.zone_clear
    if other.s >= c.s_o - clr:
        return False  # its box reaches into the zone already: standing there, it never leaves
    t_other = (c.s_o - clr - other.s) / other.v if other.v > 0.0 else np.inf
    if t_other <= 0.0:
        return False
    cap = hurry_cap(ctx.road.lanes[ego.lane], ego.s, c.s_e + clr, cfg)
    return clear_time(c.s_e + clr - ego.s, ego.v, cfg.merge_accel, cap) + spare < t_other
