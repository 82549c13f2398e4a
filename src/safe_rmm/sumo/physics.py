"""Numba kernels of one SUMO-backend control tick: CAV truth path, HDV interpolation, collisions.

SUMO steps once per control tick; our physics substeps run inside it. Over one tick:

1. :func:`cav_path` integrates the CAVs through the truth model (the same ``truth_substep`` as
   the built-in backend, commands held, crashed CAVs braking at ``a_min``), keeping every
   substep's state; the CAV commands do not depend on the HDVs within a tick, so this path is
   known before SUMO moves the HDVs.
2. SUMO steps (the HDVs react to the CAVs' states at the start of the tick).
3. :func:`fill_hdv_path` interpolates each HDV between its states at the two ends of the tick:
   constant acceleration along the chord (SUMO's ballistic update moves a vehicle by
   (v0 + v1) / 2 * dt, so this is exact for straight motion), linear heading.
4. :func:`check_path` runs our separating-axis check on every substep's true states, recording
   collision onsets exactly as ``safe_rmm.sim.physics.advance_into`` does.

:func:`sumo_poses` and :func:`hdv_rows` convert between our rows and SUMO's front-bumper,
compass-degree poses (:mod:`safe_rmm.sumo.coords`).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from safe_rmm.sim.dynamics import truth_substep
from safe_rmm.sim.physics import record_onsets
from safe_rmm.sumo.coords import from_sumo, to_sumo, unwrap_near


@njit(cache=True)
def cav_path(state, cmds, cav_idx, crashed, params, a_min, dt, n_sub):
    """(n_sub, n, 6) states after each substep of ``dt`` [s]: CAV rows through the truth model
    with the commands ``cmds`` (n, 2) held (crashed CAVs: (a_min, 0)), other rows copied."""
    cur = state.copy()
    path = np.empty((n_sub, state.shape[0], state.shape[1]))
    for k in range(n_sub):
        for c in range(cav_idx.shape[0]):
            i = cav_idx[c]
            if crashed[i]:
                truth_substep(cur, i, a_min, 0.0, params, dt)
            else:
                truth_substep(cur, i, cmds[i, 0], cmds[i, 1], params, dt)
        path[k] = cur
    return path


@njit(cache=True)
def fill_hdv_path(path, start, end, hdv_idx):
    """Fill the HDV rows of ``path`` (n_sub, n, 6) from ``start`` (n, 6) to ``end`` (m, 6), the
    HDVs' states at the tick's ends; ``end``'s heading must be unwrapped near ``start``'s."""
    n_sub = path.shape[0]
    for h in range(hdv_idx.shape[0]):
        i = hdv_idx[h]
        v0, v1 = start[i, 3], end[h, 3]
        total = 0.5 * (v0 + v1)
        for k in range(n_sub):
            tau = (k + 1) / n_sub
            f = (v0 * tau + 0.5 * (v1 - v0) * tau * tau) / total if total > 1e-12 else tau
            for c in range(3):
                path[k, i, c] = start[i, c] + f * (end[h, c] - start[i, c])
            path[k, i, 3] = v0 + tau * (v1 - v0)
            path[k, i, 4], path[k, i, 5] = end[h, 4], end[h, 5]


@njit(cache=True)
def check_path(path, length, width, touching, t0, dt, events, k):
    """Collision onsets along ``path`` (n_sub, n, >=3), substep ``s`` at time t0 + (s + 1) dt.

    ``touching`` (n, n) holds the pairs overlapping after the previous substep (updated in
    place); onsets go to rows k, k+1, ... of ``events`` as (i, j, time, relative speed).
    Returns the row after the last onset.
    """
    for s in range(path.shape[0]):
        k = record_onsets(path[s], length, width, touching, t0 + (s + 1) * dt, events, k)
    return k


@njit(cache=True)
def sumo_poses(state, idx, length):
    """(len(idx), 4) SUMO front-bumper x, y [m], compass angle [deg] and speed [m/s] of the
    vehicles ``idx`` of ``state`` (n, >=4)."""
    out = np.empty((idx.shape[0], 4))
    for k in range(idx.shape[0]):
        i = idx[k]
        out[k, 0], out[k, 1], out[k, 2] = to_sumo(state[i, 0], state[i, 1], state[i, 2], length[i])
        out[k, 3] = state[i, 3]
    return out


@njit(cache=True)
def hdv_rows(raw, state, idx, length):
    """(m, 6) states of the vehicles ``idx`` from SUMO readings ``raw`` (m, 5: front x, y [m],
    angle [deg], speed [m/s], acceleration [m/s^2]): centre pose, heading unwrapped near the
    current one in ``state``; steering (column 5) is not observed and set to 0."""
    out = np.zeros((idx.shape[0], 6))
    for k in range(idx.shape[0]):
        i = idx[k]
        x, y, psi = from_sumo(raw[k, 0], raw[k, 1], raw[k, 2], length[i])
        out[k, 0], out[k, 1], out[k, 2] = x, y, unwrap_near(psi, state[i, 2])
        out[k, 3], out[k, 4] = raw[k, 3], raw[k, 4]
    return out
