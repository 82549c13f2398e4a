"""The fused closed loop: one decision period of planner -> law -> truth model in one numba call.

The opt-in fast path (``CavEnv(..., fused=True)``) of :func:`safe_rmm.control.closed_loop.tick`
for a controller that offers a :class:`~safe_rmm.control.base.FastLaw` (only lane keeping does)
and HDVs without MOBIL; every control tick of a decision period is

    refs  = plan(...)                     # z(x_i, a_i): speed cap and lane-change offset
    u_cav = law(ego, refs)                # e.g. lane keeping, same function as control()
    u_hdv = hdv_kernel(...)               # IDM / runners / stop-and-go (no MOBIL)
    tick(state, u, ...)                   # truth model, substeps, collisions, geometry
    finish_lane_changes(...)              # planner book-keeping; the vehicles follow

with the same kernels in the same order as the generic tick, so both give the same numbers bit
for bit (tests/env/test_fast_path.py); about 3x the decisions per second of lane keeping
(``bench/sim.py --generic``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from safe_rmm.control.base import FastLaw
from safe_rmm.control.planner import Planner, finish_lane_changes, plan
from safe_rmm.control.simple import LANE_KEEPING, lane_keeping
from safe_rmm.sim.drivers import HdvDrivers, hdv_kernel
from safe_rmm.sim.physics import geometry
from safe_rmm.sim.physics import tick as truth_tick
from safe_rmm.sim.world import World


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


def can_fuse(world: World) -> bool:
    """Whether the HDVs' commands are exactly :func:`hdv_kernel` (plain drivers, no MOBIL, which
    runs in Python between ticks), so that :func:`run_decision` may replace ``World.step``."""
    return type(world.drivers) is HdvDrivers and not world.drivers.cfg.mobil


class FusedLoop:
    """:func:`run_decision` bound to one episode's ``world``, ``planner`` and ``law``.

    Their arrays are updated in place all episode (only the world's geometry and clock are
    replaced), so the arguments that stay the same objects are gathered once, here, instead of
    at every decision period.
    """

    def __init__(self, world: World, planner: Planner, law: FastLaw) -> None:
        self.world, self.planner, self.law, self.drivers = world, planner, law, world.drivers
        vc, dr, road, pc = world.vehicle, world.drivers, world.road, planner.cfg
        lt = planner.table(world)
        self._head = (law.code, law.params, world.state, world.lane)  # before the geometry
        self._tail = (  # after the geometry (s, d, leader, gap)
            world.crashed,
            world.touching,
            world.length,
            world.width,
            world.params,
            world.lane_width,
            world.cav_idx,
            world.cav_pos,
            world.hdv_idx,
            road.pts,
            road.cum,
            road.offsets,
            vc.a_min,
            vc.a_max,
            vc.wheelbase,
            vc.steer_max,
            dr.behaviour,
            dr.v_des,
            dr.lc_d0,
            dr.lc_t0,
            dr.cfg.lane_change_time,
            dr.sg,
            dr.phase,
            dr.phase_t,
            dr.idm,
            planner.a_ref,
            planner.changing,
            planner.lc_t0,
            planner.lc_d0,
            planner.lc_s0,
            planner.lc_len,
            planner.lc_from,
            planner.target_lane,
            pc.lat_accel_max,
            pc.lc_done_offset,
            pc.lc_timeout,
            world.lane_width - pc.lc_start_offset,
            lt.speed_limit,
            lt.kappa_s,
            lt.kappa,
            lt.kappa_off,
        )
        self._shape = (None, None, 0, None)  # (ticks, duration) -> substeps, event buffer

    def bound_to(self, world: World, planner: Planner, law: FastLaw) -> bool:
        """Whether this loop runs exactly these objects."""
        return (
            self.world is world
            and self.planner is planner
            and self.law is law
            and self.drivers is world.drivers
        )

    def run(self, ticks: int, duration: float):
        """:func:`run_fused` on the bound world and planner."""
        world = self.world
        if self._shape[:2] != (ticks, duration):
            n_sub = world.n_substeps(duration)
            self._shape = (ticks, duration, n_sub, world.event_buffer(ticks, n_sub))
        n_sub, events = self._shape[2:]
        n, n_cav = len(world.kind), len(world.cav_idx)
        speed_sum, hits, u = np.zeros(n_cav), np.zeros(n_cav), np.empty((n_cav, 2))
        geo, leader = np.empty((4, n)), np.empty(n, dtype=np.int64)
        k = run_decision(
            ticks,
            duration,
            n_sub,
            world.time,
            *self._head,
            world.s,
            world.d,
            world.leader,
            world.gap,
            *self._tail,
            events,
            speed_sum,
            hits,
            u,
            geo,
            leader,
        )
        world.s, world.d, world.lane_heading, world.gap = geo  # fresh arrays, as World.step gives
        world.leader = leader
        if k:
            world.add_collisions(events[:k])
        times = []
        t = world.time
        for _ in range(ticks):
            t += duration
            times.append(t)
        world.time = t
        return speed_sum, hits, u, times


def run_fused(world: World, planner: Planner, law: FastLaw, ticks: int, duration: float):
    """Run :func:`run_decision` on ``world`` and ``planner`` and book its results back.

    Afterwards ``world`` holds the new geometry, collisions and clock (advanced tick by tick, as
    ``World.step`` does). Returns (speed_sum (n_cav,) [m/s summed over ticks], hits (n_cav,),
    last commands u (n_cav, 2), clock after each tick (ticks,) [s]). A caller that runs many
    decision periods of one episode keeps a :class:`FusedLoop` instead.
    """
    return FusedLoop(world, planner, law).run(ticks, duration)
