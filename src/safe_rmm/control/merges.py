"""Merges (case iii): may an ego go ahead of another vehicle at a merge, and where does it wait.

After a merge the other vehicle follows the ego on the shared lane. An HDV that does not react
(a red-light runner) rear-ends an ego that merged too close in front of it, and the ego cannot
hurry more than the turn's curve speed allows. :func:`merge_gap_ok` checks the gap against the
worst-case arrival of the other; :func:`merge_wait` is where a yielding ego waits (used by
:mod:`safe_rmm.control.neighbours`).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from safe_rmm.control.selection_inputs import (
    Approach,
    Conflict,
    EgoView,
    SelectContext,
    hurry_cap,
)
from safe_rmm.sim.road import Road

MERGE_APART = 4.85  # [m] centre distance beyond which two 4.5 x 1.8 m bodies cannot touch


def merge_wait(road: Road, lane: int, other: int, s_merge: float, step: float = 0.25) -> float:
    """Last s before ``s_merge`` on ``lane`` at least ``MERGE_APART`` from ``other``'s centre."""
    s = np.arange(s_merge, max(s_merge - 60.0, 0.0), -step)
    _, d = road.lanes[other].to_frenet(road.lanes[lane].position(s))
    apart = np.nonzero(np.abs(d) >= MERGE_APART)[0]
    return float(s[apart[0]]) if len(apart) else 0.0


@njit(cache=True)
def merge_gap_ok(gap_e, v_e, v_curve, v_limit, accel, gap_j, v_j, need, clear, horizon, dt=0.05):
    """True if the ego can merge ahead of another vehicle and stay clear of it.

    Positions are arc lengths relative to the merge point on the shared lane [m]: the ego at
    ``gap_e`` (negative before the merge) with speed ``v_e``, the other at ``gap_j`` with its
    worst-case (fastest) speed ``v_j``, kept constant (it does not react). The ego's pessimistic
    profile: it accelerates at ``accel`` but is capped at ``v_curve`` until ``clear`` metres past
    the merge point, then at ``v_limit``. The gap ``x_e - x_j`` must stay >= ``need`` [m] at
    every time the other is within ``need`` of the merge point or past it, for ``horizon``
    seconds after the ego has cleared.
    """
    x_e, v, x_j, t, t_clear = gap_e, min(v_e, v_curve), gap_j, 0.0, -1.0
    while t_clear < 0.0 or t < t_clear + horizon:
        if x_j > -need and x_e - x_j < need:
            return False
        if t_clear < 0.0 and x_e >= clear:
            t_clear = t
        cap = v_curve if x_e < clear else v_limit
        v_next = min(v + accel * dt, cap)
        x_e += 0.5 * (v + v_next) * dt
        v = v_next
        x_j += v_j * dt
        t += dt
        if t > 60.0:  # the ego never clears (standing still): it cannot go first
            return False
    return True


def merge_ahead_ok(ego: EgoView, ctx: SelectContext, c: Conflict, other: Approach) -> bool:
    """:func:`merge_gap_ok` for the ego at (``ego.s``, ``ego.v``) on ``ego.lane`` merging at
    ``c.s_e`` ahead of a vehicle approaching the merge as ``other`` on lane ``c.other``."""
    cfg, ln = ctx.barrier, ctx.road.lanes[ego.lane]
    clr = cfg.zone_clear
    v_curve = hurry_cap(ln, ego.s, c.s_e + clr, cfg)
    need = cfg.length + cfg.clearance + cfg.merge_headway * max(other.v, 0.0)
    return bool(
        merge_gap_ok(
            ego.s - c.s_e,
            ego.v,
            v_curve,
            ln.speed_limit,
            cfg.merge_accel,
            other.s - c.s_o,
            max(other.v, 0.0),
            need,
            clr,
            cfg.merge_horizon,
        )
    )
