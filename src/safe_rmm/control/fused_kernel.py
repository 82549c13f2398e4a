"""The fused closed loop's kernel: one decision period of planner -> law -> truth model in one
numba call.

:func:`run_decision` is the body of the opt-in fast path (:mod:`safe_rmm.control.fused`) of
:func:`safe_rmm.control.closed_loop.tick` for a controller that offers a
:class:`~safe_rmm.control.base.FastLaw` (only lane keeping does) and HDVs without MOBIL; every
control tick of a decision period is

    refs  = plan(...)                     # z(x_i, a_i): speed cap and lane-change offset
    u_cav = law(ego, refs)                # e.g. lane keeping, same function as control()
    u_hdv = hdv_kernel(...)               # IDM / runners / stop-and-go (no MOBIL)
    tick(state, u, ...)                   # truth model, substeps, collisions, geometry
    finish_lane_changes(...)              # planner book-keeping; the vehicles follow

with the same kernels in the same order as the generic tick, so both give the same numbers bit
for bit (tests/env/test_fast_path.py).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from safe_rmm.control.planner_kernels import finish_lane_changes, plan
from safe_rmm.control.simple import LANE_KEEPING, lane_keeping
from safe_rmm.sim.drivers import hdv_kernel
from safe_rmm.sim.physics import geometry
from safe_rmm.sim.physics import tick as truth_tick


@njit(cache=True)
def run_decision(
    ticks,
    duration,
    n_sub,
    t0,
    law,
    law_params,
    state,
    lane,
    s,
    d,
    leader,
    gap,
    crashed,
    touching,
    length,
    width,
    params,
    lane_width,
    cav_idx,
    cav_pos,
    hdv_idx,
    pts,
    cum,
    offsets,
    a_min,
    a_max,
    wheelbase,
    steer_max,
    behaviour,
    v_des,
    hdv_lc_d0,
    hdv_lc_t0,
    hdv_lc_dur,
    sg,
    phase,
    phase_t,
    idm,
    a_ref,
    changing,
    lc_t0,
    lc_d0,
    lc_s0,
    lc_len,
    lc_from,
    target_lane,
    a_lat,
    done_offset,
    timeout,
    stay_offset,
    speed_limit,
    kappa_s,
    kappa,
    kappa_off,
    events,
    speed_sum,
    hits,
    u_cav,
    geo,
    leader_out,
):
    """Run ``ticks`` control ticks of ``duration`` [s] (``n_sub`` substeps each) from ``t0``.

    Updates in place the world's ``state``, ``crashed``, ``touching`` and ``lane`` (an aborted
    lane change), the planner's ``changing`` and ``target_lane`` and the drivers' ``phase`` /
    ``phase_t``. Outputs:
    ``speed_sum`` (n_cav,) CAV speeds summed over the ticks [m/s], ``hits`` (n_cav,) collision
    onsets per CAV, ``u_cav`` (n_cav, 2) the last tick's CAV commands, ``geo`` (4, n) the final
    (s, d, lane heading, gap) and ``leader_out`` (n,) the final leaders; collision onsets go to
    ``events`` from row 0.
    ``cav_pos`` (n,) maps a world index to its CAV index (-1 for HDVs).

    Returns:
        The number of collision onsets written to ``events``.
    """
    n = state.shape[0]
    cmds = np.zeros((n, 2))
    heading = np.zeros(n)
    t, k = t0, 0
    for _ in range(ticks):
        for c in range(cav_idx.shape[0]):
            i = cav_idx[c]
            v_ref, d0, s0, length_lc = plan(
                c,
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
            )
            if law == LANE_KEEPING:
                a, phi = lane_keeping(
                    state[i, 0],
                    state[i, 1],
                    state[i, 2],
                    state[i, 3],
                    lane[i],
                    s[i],
                    a_ref[c],
                    v_ref,
                    d0,
                    s0,
                    length_lc,
                    law_params[0],
                    a_min,
                    a_max,
                    wheelbase,
                    steer_max,
                    pts,
                    cum,
                    offsets,
                )
            else:
                raise ValueError("run_decision: unknown FastLaw code")
            u_cav[c, 0], u_cav[c, 1] = a, phi
        cmds[:] = 0.0
        for c in range(cav_idx.shape[0]):
            cmds[cav_idx[c], 0], cmds[cav_idx[c], 1] = u_cav[c, 0], u_cav[c, 1]
        if hdv_idx.shape[0] > 0:
            u_hdv = hdv_kernel(
                t,
                state,
                hdv_idx,
                behaviour,
                v_des,
                leader,
                gap,
                lane,
                s,
                hdv_lc_d0,
                hdv_lc_t0,
                hdv_lc_dur,
                sg,
                phase,
                phase_t,
                idm,
                a_min,
                a_max,
                wheelbase,
                steer_max,
                pts,
                cum,
                offsets,
            )
            for h in range(hdv_idx.shape[0]):
                cmds[hdv_idx[h], 0], cmds[hdv_idx[h], 1] = u_hdv[h, 0], u_hdv[h, 1]
        k_new, s, d, heading, leader, gap = truth_tick(
            state,
            lane,
            cmds,
            crashed,
            touching,
            length,
            width,
            params,
            a_min,
            t,
            duration,
            n_sub,
            pts,
            cum,
            offsets,
            lane_width,
            events,
            k,
        )
        for e in range(k, k_new):
            for v in (int(events[e, 0]), int(events[e, 1])):
                if cav_pos[v] >= 0:
                    hits[cav_pos[v]] += 1.0
        k = k_new
        t = t + duration
        if finish_lane_changes(
            changing,
            lc_t0,
            lc_s0,
            lc_len,
            lc_from,
            cav_idx,
            target_lane,
            s,
            d,
            t,
            done_offset,
            timeout,
            stay_offset,
        ):
            for c in range(cav_idx.shape[0]):  # the vehicles follow their target lanes
                lane[cav_idx[c]] = target_lane[c]
            s, d, heading, leader, gap = geometry(
                state, lane, length, width, pts, cum, offsets, lane_width
            )
        for c in range(cav_idx.shape[0]):
            speed_sum[c] += state[cav_idx[c], 3]
    geo[0], geo[1], geo[2], geo[3] = s, d, heading, gap
    leader_out[:] = leader
    return k
