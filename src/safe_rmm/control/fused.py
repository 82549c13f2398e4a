"""The fused closed loop bound to an episode: the opt-in fast path (``CavEnv(..., fused=True)``)
of :func:`safe_rmm.control.closed_loop.tick`.

:func:`can_fuse` says whether a world's HDVs allow it (plain drivers, no MOBIL);
:class:`FusedLoop` gathers once the arrays of one episode's world, planner and
:class:`~safe_rmm.control.base.FastLaw` that :func:`~safe_rmm.control.fused_kernel.run_decision`
updates in place, runs a decision period and books its results back into the world (geometry,
collisions, clock). About 3x the decisions per second of lane keeping on the generic path
(``bench/sim.py --generic``).
"""

from __future__ import annotations

import numpy as np

from safe_rmm.control.base import FastLaw
from safe_rmm.control.fused_kernel import run_decision
from safe_rmm.control.planner import Planner
from safe_rmm.sim.drivers import HdvDrivers
from safe_rmm.sim.world import World


def can_fuse(world: World) -> bool:
    """Whether the HDVs' commands are exactly :func:`~safe_rmm.sim.drivers.hdv_kernel` (plain
    drivers, no MOBIL, which runs in Python between ticks), so that
    :func:`~safe_rmm.control.fused_kernel.run_decision` may replace ``World.step``."""
    return type(world.drivers) is HdvDrivers and not world.drivers.cfg.mobil


class FusedLoop:
    """:func:`~safe_rmm.control.fused_kernel.run_decision` bound to one episode's ``world``,
    ``planner`` and ``law``.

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
        self._shape: tuple = (None, None, 0, None)  # (ticks, duration) -> substeps, event buffer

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
    """Run :func:`~safe_rmm.control.fused_kernel.run_decision` on ``world`` and ``planner`` and
    book its results back.

    Afterwards ``world`` holds the new geometry, collisions and clock (advanced tick by tick, as
    ``World.step`` does). Returns (speed_sum (n_cav,) [m/s summed over ticks], hits (n_cav,),
    last commands u (n_cav, 2), clock after each tick (ticks,) [s]). A caller that runs many
    decision periods of one episode keeps a :class:`FusedLoop` instead.
    """
    return FusedLoop(world, planner, law).run(ticks, duration)
