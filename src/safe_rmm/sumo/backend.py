"""``SumoWorld``: the true world with its HDVs driven by SUMO (``backend = "sumo"``).

A :class:`~safe_rmm.sim.world.World` whose ``step`` co-simulates one control tick:

    path = cav_path(state, commands)          # our truth model, every substep (CAV rows)
    session.move(CAVs, path[-1])              # CAV states written into SUMO (moveToXY, setSpeed)
    drivers.command(...)                      # runners, stop-and-go, crash braking
    session.step()                            # SUMO's HDVs react to the CAVs at time t
    hdv = session.read(HDVs)                  # HDV states at t + dt, into our struct of arrays
    fill_hdv_path(path, state, hdv)           # HDVs interpolated at the substeps
    check_path(path)                          # our SAT collision check at every substep

SUMO steps at the control tick (``env.control_period``), our physics at ``env.substep``. The world
keeps the same arrays, lanes, geometry and collision records as the built-in one, so the
environment's observation, noise and reward are unchanged. Its drivers are not
:class:`~safe_rmm.sim.drivers.HdvDrivers`, which turns the environment's fused fast path off.
"""

from __future__ import annotations

import functools
from importlib import metadata

import numpy as np

from safe_rmm.scenarios import Layout, Spawn
from safe_rmm.sim.world import HDV, Collision, World
from safe_rmm.sumo.bridge import SumoSession, sumo_options
from safe_rmm.sumo.drivers import FREE_MODE, NO_LANE_CHANGES, SumoDrivers, vtypes_xml
from safe_rmm.sumo.network import SumoNetwork, build_network, cache_root, cached_files, content_key
from safe_rmm.sumo.physics import cav_path, check_path, fill_hdv_path, hdv_rows, sumo_poses


@functools.lru_cache(maxsize=16)
def _vtypes_file(vehicle, drivers, sumo_cfg):
    text = vtypes_xml(vehicle, drivers, sumo_cfg)
    files = {"vtypes.add.xml": text}
    folder = cached_files(
        cache_root(sumo_cfg.cache_dir), content_key(files, metadata.version("eclipse-sumo")), files
    )
    return folder / "vtypes.add.xml"


class SumoWorld(World):
    """A world whose HDV rows come from SUMO each control tick (CAV rows: our truth model).

    Build it with :meth:`spawn`. Extra attributes: ``session`` (the libsumo session),
    ``network`` (routes per lane), ``ids`` (n,) SUMO id of each vehicle.
    """

    def __init__(
        self,
        layout: Layout,
        cfg,
        sp: Spawn,
        drivers: SumoDrivers,
        session: SumoSession,
        network: SumoNetwork,
        ids: list[str],
    ) -> None:
        super().__init__(
            layout.road,
            cfg.vehicle,
            sp.state,
            sp.kind,
            sp.lane,
            drivers,
            cfg.env.substep,
            layout.road.lanes[0].width,
        )
        self.session, self.network, self.ids = session, network, list(ids)
        self._lane_of = {(r.id, r.lane_index): lane for lane, r in enumerate(network.routes)}
        self.hdv_ids = [ids[i] for i in self.hdv_idx]
        self.cav_ids = [ids[i] for i in self.cav_idx]

    @classmethod
    def spawn(cls, layout: Layout, cfg, sp: Spawn, seed: int) -> SumoWorld:
        """(Re)load SUMO with the scenario's network and insert the spawned vehicles.

        ``seed`` is SUMO's random seed (from the episode's HDV-behaviour stream)."""
        scfg = cfg.scenario
        net = build_network(scfg, cfg.env.sumo.exit_extension, cfg.env.sumo.cache_dir)
        opts = sumo_options(
            net.net_file,
            _vtypes_file(cfg.vehicle, cfg.drivers, cfg.env.sumo),
            cfg.env.control_period,
            int(seed) % (2**31 - 1),
            cfg.env.sumo.warnings,
            cfg.drivers.lane_change_time if cfg.drivers.mobil else None,
        )
        session = SumoSession(opts, cfg.env.control_period)
        session.start()
        hdv = np.nonzero(sp.kind == HDV)[0]
        ids = [f"cav{i}" for i in range(len(sp.kind))]  # CAVs first: cav0 .. cav{n_cav-1}
        for k, i in enumerate(hdv):
            ids[i] = f"hdv{k}"
        front = sumo_poses(sp.state, np.arange(len(ids)), np.full(len(ids), cfg.vehicle.length))
        for i, vid in enumerate(ids):
            hdv_i = sp.kind[i] == HDV
            session.add(
                vid,
                net.routes[int(sp.lane[i])],
                "hdv" if hdv_i else "cav",
                front[i, :3],
                front[i, 3],
            )
            if not hdv_i:
                session.vehicle.setSpeedMode(vid, FREE_MODE)
                session.vehicle.setLaneChangeMode(vid, NO_LANE_CHANGES)
        drivers = SumoDrivers(
            [ids[i] for i in hdv], sp.behaviour, sp.v_des, sp.stop_go, cfg.drivers, cfg.vehicle
        )
        drivers.setup(session.vehicle)
        session.step()  # realises the insertion: SUMO now holds the spawn state
        session.observe(drivers.ids)
        return cls(layout, cfg, sp, drivers, session, net, ids)

    def step(self, cav_commands: np.ndarray, duration: float) -> list[Collision]:
        """Advance ``duration`` [s] (one SUMO step) with CAV commands (n_cav, 2) held."""
        if abs(duration - self.session.step_length) > 1e-9:
            raise ValueError(
                f"the SUMO backend steps at {self.session.step_length} s, not {duration} s"
            )
        cmds = self._cmds
        cmds[:] = 0.0
        cmds[self.cav_idx] = cav_commands
        n_sub = self.n_substeps(duration)
        dt = duration / n_sub
        path = cav_path(
            self.state, cmds, self.cav_idx, self.crashed, self.params, self.vehicle.a_min, dt, n_sub
        )
        if len(self.cav_idx):
            self.session.move(self.cav_ids, sumo_poses(path[-1], self.cav_idx, self.length))
        hdv = self.hdv_idx
        self.drivers.command(
            self.session.vehicle, self.time, self.state[hdv, 3], self.crashed[hdv], duration
        )
        self.session.step()
        if len(hdv):
            fill_hdv_path(path, self.state, self._read_hdvs(), hdv)
        events = self.event_buffer(1, n_sub)
        k = check_path(path, self.length, self.width, self.touching, self.time, dt, events, 0)
        self.state[:] = path[-1]
        for e in events[:k]:
            self.crashed[int(e[0])] = self.crashed[int(e[1])] = True
        self.update_geometry()
        self.time += duration
        return self.add_collisions(events[:k])

    def _read_hdvs(self) -> np.ndarray:
        """(m, 6) HDV states after the SUMO step (heading continuous with the current one); the
        HDVs' lanes follow SUMO's lane changes on their first edge."""
        raw, roads, lanes = self.session.read(self.hdv_ids)
        for h, i in enumerate(self.hdv_idx):
            route = self.network.routes[self.lane[i]]
            if roads[h] == route.edges[0]:
                self.lane[i] = self._lane_of.get((route.id, lanes[h]), self.lane[i])
        return hdv_rows(raw, self.state, self.hdv_idx, self.length)

    def close(self) -> None:
        """End the SUMO simulation (if no other episode has taken libsumo over since)."""
        self.session.close()
