"""The truth model's control tick as numba kernels: physics substeps, collision onsets, geometry.

:func:`tick` is one control tick for given commands: crashed vehicles brake to a stop, the truth
model runs its substeps (:func:`advance_into`) with an all-pairs overlap check after each
(:func:`record_onsets`: a collision is recorded once, at its onset), then the Frenet coordinates
and lane leaders of the new state follow (:func:`geometry`). :class:`~safe_rmm.sim.world.World`
calls it once per tick, and the fused closed loop (:mod:`safe_rmm.control.fused`) calls the same
kernel inside its own loop.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from safe_rmm.sim.collision import rect_overlap
from safe_rmm.sim.dynamics import truth_update
from safe_rmm.sim.road import project_on_lanes
from safe_rmm.sim.tracking import lane_leaders

LEADER_HORIZON = 100.0  # [m] look-ahead of the lane-leader search


@njit(cache=True)
def advance_into(state, cmds, params, dt, n_sub, length, width, touching, t0, events, k):
    """Integrate ``n_sub`` substeps of ``dt`` in place, appending collision onsets to ``events``.

    Args:
        state: (n, 6) true states (x, y, psi, v, a, phi), modified in place.
        cmds: (n, 2) commands (a, phi), held over the substeps.
        touching: (n, n) bool, pairs overlapping after the previous substep, updated in place.
        t0: simulation time at the start [s].
        events: (m, 4) buffer of rows (i, j, time, relative speed); onsets go to rows k, k+1, ...

    Returns:
        The row after the last onset written.
    """
    n = state.shape[0]
    wb, a_max, a_min, jerk, s_max, s_rate, a_lag, s_lag, v_max = (
        params[0],
        params[1],
        params[2],
        params[3],
        params[4],
        params[5],
        params[6],
        params[7],
        params[8],
    )
    for step in range(n_sub):
        for i in range(n):  # truth_substep(state, i, ...) on scalars
            (state[i, 0], state[i, 1], state[i, 2], state[i, 3], state[i, 4], state[i, 5]) = (
                truth_update(
                    state[i, 0],
                    state[i, 1],
                    state[i, 2],
                    state[i, 3],
                    state[i, 4],
                    state[i, 5],
                    cmds[i, 0],
                    cmds[i, 1],
                    wb,
                    a_max,
                    a_min,
                    jerk,
                    s_max,
                    s_rate,
                    a_lag,
                    s_lag,
                    v_max,
                    dt,
                )
            )
        k = record_onsets(state, length, width, touching, t0 + (step + 1) * dt, events, k)
    return k


@njit(cache=True)
def record_onsets(state, length, width, touching, t, events, k):
    """Collision onsets among the bodies of ``state`` (n, >=4: x, y, psi, v) at time ``t``.

    A pair overlapping now but not in ``touching`` (n, n; updated in place) is an onset, written
    to row ``k`` of ``events`` as (i, j, time, relative speed). Returns the next free row.
    """
    n = state.shape[0]
    for i in range(n):
        for j in range(i + 1, n):
            hit = rect_overlap(
                state[i, 0],
                state[i, 1],
                state[i, 2],
                length[i],
                width[i],
                state[j, 0],
                state[j, 1],
                state[j, 2],
                length[j],
                width[j],
            )
            if hit and not touching[i, j]:
                dvx = state[i, 3] * np.cos(state[i, 2]) - state[j, 3] * np.cos(state[j, 2])
                dvy = state[i, 3] * np.sin(state[i, 2]) - state[j, 3] * np.sin(state[j, 2])
                events[k, 0], events[k, 1], events[k, 2] = i, j, t
                events[k, 3] = np.hypot(dvx, dvy)
                k += 1
            touching[i, j] = hit
    return k


@njit(cache=True)
def advance(state, cmds, params, dt, n_sub, length, width, touching, t0):
    """:func:`advance_into` with a fresh buffer; returns the collision onsets (k, 4)."""
    n = state.shape[0]
    events = np.empty((n * n * n_sub, 4))
    k = advance_into(state, cmds, params, dt, n_sub, length, width, touching, t0, events, 0)
    return events[:k]


@njit(cache=True)
def kinematics(state):
    """(n, 4) position and Cartesian velocity (x, y, vx, vy) [m, m/s] of states (n, >=4)."""
    out = np.empty((state.shape[0], 4))
    for j in range(state.shape[0]):
        out[j, 0], out[j, 1] = state[j, 0], state[j, 1]
        out[j, 2] = state[j, 3] * np.cos(state[j, 2])
        out[j, 3] = state[j, 3] * np.sin(state[j, 2])
    return out


@njit(cache=True)
def geometry(state, lane, length, width, pts, cum, offsets, lane_width):
    """Frenet (s, d, lane heading) of each vehicle on its lane, and lane leaders (leader, gap)."""
    s, d, heading = project_on_lanes(state[:, :2], lane, pts, cum, offsets)
    leader, gap = lane_leaders(
        state, lane, s, length, width, pts, cum, offsets, lane_width, LEADER_HORIZON
    )
    return s, d, heading, leader, gap


@njit(cache=True)
def tick(
    state,
    lane,
    cmds,
    crashed,
    touching,
    length,
    width,
    params,
    a_min,
    t0,
    duration,
    n_sub,
    pts,
    cum,
    offsets,
    lane_width,
    events,
    k,
):
    """One control tick of ``duration`` [s] from time ``t0`` with the commands ``cmds`` (n, 2).

    Crashed vehicles brake to a stop (their rows of ``cmds`` are overwritten); the truth model
    runs ``n_sub`` substeps with a collision check after each; onsets go to ``events`` from row
    ``k`` on and mark both vehicles in ``crashed``. Returns (next row, s, d, lane heading, leader,
    gap) with the geometry of the new state.
    """
    for i in range(state.shape[0]):
        if crashed[i]:
            cmds[i, 0], cmds[i, 1] = a_min, 0.0
    k_end = advance_into(
        state, cmds, params, duration / n_sub, n_sub, length, width, touching, t0, events, k
    )
    for e in range(k, k_end):
        crashed[int(events[e, 0])] = True
        crashed[int(events[e, 1])] = True
    s, d, heading, leader, gap = geometry(state, lane, length, width, pts, cum, offsets, lane_width)
    return k_end, s, d, heading, leader, gap
