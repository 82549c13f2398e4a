"""The planner's per-tick numba kernels, over all CAVs at once (struct-of-arrays state).

:func:`speed_cap` (the lane's speed limit, capped by the curvature over :data:`REF_HORIZON`),
:func:`blend_offset` (the smoothstep lane-change path), :func:`plan` (one CAV's reference),
:func:`finish_lane_changes` (completion and abort of lane changes) and :func:`action_masks`
(where a lane change may start). :class:`~safe_rmm.control.planner.Planner` calls them on its
state each tick, the fused closed loop (:mod:`safe_rmm.control.fused_kernel`) calls the same
kernels inside its loop, the lane-keeping law (:mod:`safe_rmm.control.simple`) follows
:func:`blend_offset` and the observation's action masks (:mod:`safe_rmm.env.view`) are
:func:`action_masks`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from safe_rmm.control.actions import CHANGE_LANE_LEFT, CHANGE_LANE_RIGHT
from safe_rmm.control.lanes import max_curvature

REF_HORIZON = 25.0  # [m] ahead of the CAV over which the curve speed cap looks


def curve_speed(lane, s: float, horizon: float, a_lat: float) -> float:
    """Highest speed [m/s] whose lateral acceleration stays below ``a_lat`` over ``horizon`` m."""
    k = lane.max_curvature(s - 2.0, s + horizon)
    return float(np.sqrt(a_lat / k)) if k > 1e-6 else float("inf")


@njit(cache=True)
def speed_cap(lane, s, a_lat, speed_limit, kappa_s, kappa, kappa_off):
    """Reference speed [m/s] on ``lane`` at ``s``: the limit, capped by :func:`curve_speed`."""
    k = max_curvature(lane, s - 2.0, s + REF_HORIZON, kappa_s, kappa, kappa_off)
    cap = np.sqrt(a_lat / k) if k > 1e-6 else np.inf
    return min(speed_limit[lane], cap)


@njit(cache=True)
def blend_offset(s, d0, s0, length):
    """:meth:`Reference.d_ref` for one ``s`` [m]: ``d0 * (1 - smoothstep((s - s0) / length))``."""
    u = min(max((s - s0) / length, 0.0), 1.0)
    return d0 * (1.0 - u * u * (3.0 - 2.0 * u))


@njit(cache=True)
def plan(
    k,
    i,
    target_lane,
    s,
    changing,
    lc_d0,
    lc_s0,
    lc_len,
    a_lat,
    speed_limit,
    kappa_s,
    kappa,
    kappa_off,
):
    """Reference of CAV ``k`` (world index ``i``): (v_ref, d0, s0, length) of its path."""
    v_ref = speed_cap(target_lane[k], s[i], a_lat, speed_limit, kappa_s, kappa, kappa_off)
    if changing[k]:
        return v_ref, lc_d0[k], lc_s0[k], lc_len[k]
    return v_ref, 0.0, 0.0, 1.0


@njit(cache=True)
def finish_lane_changes(
    changing,
    lc_t0,
    lc_s0,
    lc_len,
    lc_from,
    cav_idx,
    target_lane,
    s,
    d,
    time,
    done_offset,
    timeout,
    stay_offset,
):
    """Clear ``changing[k]`` (in place) where CAV k reached its new centre line or timed out.

    A change that times out with the vehicle still more than ``stay_offset`` [m] from the new
    centre line (lane width minus ``lc_start_offset``: it has not left its old lane) is aborted:
    ``target_lane[k]`` (in place) goes back to ``lc_from[k]``, the lane it started from.
    Returns whether any target was given back (the vehicles must then follow it).
    """
    reverted = False
    for k in range(cav_idx.shape[0]):
        if not changing[k]:
            continue
        i = cav_idx[k]
        done = abs(d[i]) < done_offset and s[i] > lc_s0[k] + 0.5 * lc_len[k]
        if done or time - lc_t0[k] >= timeout:
            changing[k] = False
            if not done and abs(d[i]) > stay_offset and lc_from[k] >= 0:
                target_lane[k] = lc_from[k]
                reverted = True
    return reverted


@njit(cache=True)
def action_masks(
    out, cav_idx, lane, s, d, changing, crashed, left, right, change_lo, change_hi, start_offset
):
    """Fill ``out`` (n_cav, n_actions) int8: 1 where an action is available to CAV k.

    A lane change may start only inside the lane's change zone, when none is under way, and
    when the vehicle is within ``start_offset`` [m] of its lane's centre line (a change that
    timed out half-way must settle before the next one).
    """
    out[:] = 1
    for k in range(cav_idx.shape[0]):
        i = cav_idx[k]
        ln = lane[i]
        free = (
            change_lo[ln] <= s[i] <= change_hi[ln]
            and not changing[k]
            and not crashed[i]
            and abs(d[i]) <= start_offset
        )
        out[k, CHANGE_LANE_LEFT] = free and left[ln] >= 0
        out[k, CHANGE_LANE_RIGHT] = free and right[ln] >= 0
