"""The libsumo session: start or reload SUMO, insert vehicles, move CAVs, step, read HDVs.

libsumo is SUMO linked into this process: fast (no socket), but **one simulation per process**.
Each :class:`SumoSession` (one per episode) reloads that simulation in :meth:`SumoSession.start`
and becomes its owner; a session whose simulation another one has since reloaded refuses to
step. Parallel workers (the evaluation pool, training rollouts) are separate processes, so each
has its own SUMO.

SUMO is configured so that it never hides or resolves a collision by itself: no collision action
(``--collision.action none``; our checker finds collisions), no teleports
(``--time-to-teleport -1``), and after every step :meth:`SumoSession.step` checks that every
vehicle inserted is still there, raising :class:`SumoVehicleLost` otherwise.

Clock: vehicles are inserted (``moveToXY`` on a pending vehicle places it exactly, bypassing
SUMO's insertion checks) and realised by one SUMO step, so SUMO's clock runs one step (one control
tick) ahead of the world's: at world time t, SUMO's time is t + step_length.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from safe_rmm.sumo.network import Route

_STATE = {"started": False, "owner": None}  # libsumo's one simulation in this process
# moveToXY keepRoute bits: exact position (2), and mapped onto the vehicle's route (+1), which is
# also ten times faster than a search of the whole network at the intersection
EXACT_ANYWHERE, EXACT_ON_ROUTE = 2, 3


class SumoVehicleLost(RuntimeError):
    """SUMO removed or teleported a vehicle that should still be in the simulation."""


def _libsumo():
    import sumo  # noqa: F401, I001  (sets SUMO_HOME before libsumo loads)
    import libsumo

    return libsumo


def sumo_options(
    net_file: Path,
    additional: Path,
    step_length: float,
    seed: int,
    warnings: bool = False,
    lane_change_time: float | None = None,
) -> list[str]:
    """Command-line options of one SUMO run (without the binary name)."""
    opts = [
        "-n",
        str(net_file),
        "--additional-files",
        str(additional),
        "--step-length",
        f"{step_length:.6g}",
        "--begin",
        "0",
        "--seed",
        str(seed),
        "--step-method.ballistic",
        "true",
        "--collision.action",
        "none",
        "--collision.check-junctions",
        "false",
        "--time-to-teleport",
        "-1",
        "--time-to-teleport.highways",
        "-1",
        "--no-step-log",
        "true",
        "--duration-log.disable",
        "true",
        "--xml-validation",
        "never",
        "--no-warnings",
        "false" if warnings else "true",
    ]
    if lane_change_time is not None:
        opts += ["--lanechange.duration", f"{lane_change_time:.6g}"]
    return opts


class SumoSession:
    """One episode's SUMO simulation (see the module docstring for the libsumo rules).

    Args:
        options: from :func:`sumo_options`.
        step_length: SUMO's step [s] (the control tick).
    """

    def __init__(self, options: list[str], step_length: float) -> None:
        self.options, self.step_length = list(options), step_length
        self.ids: list[str] = []
        self.ls = _libsumo()
        self.vehicle = self.ls.vehicle  # the libsumo vehicle domain, for driver commands

    # ------------------------------------------------------------------ life
    def start(self) -> None:
        """Start SUMO, or reload it when this process runs one already; take ownership."""
        if _STATE["started"]:
            self.ls.load(self.options)
        else:
            self.ls.start(["sumo", *self.options])
            _STATE["started"] = True
        _STATE["owner"] = self
        self.ids = []

    def close(self) -> None:
        """End the simulation if this session still owns it."""
        if _STATE["owner"] is self:
            self.ls.close()
            _STATE["started"], _STATE["owner"] = False, None

    def _check_owner(self) -> None:
        if _STATE["owner"] is not self:
            raise RuntimeError(
                "libsumo runs one simulation per process and another SUMO "
                "environment has reset it since: play one episode at a time "
                "per process (or use separate worker processes)"
            )

    # -------------------------------------------------------------- vehicles
    def add_route(self, route: Route) -> None:
        if route.id not in self.ls.route.getIDList():
            self.ls.route.add(route.id, list(route.edges))

    def add(
        self, vid: str, route: Route, vtype: str, front: tuple[float, float, float], speed: float
    ) -> None:
        """Insert ``vid`` on ``route`` with its front bumper at ``front`` (x, y [m], compass
        angle [deg]) and ``speed`` [m/s], exactly there (also where SUMO's insertion checks would
        refuse); it is in the simulation after the next :meth:`step`."""
        self._check_owner()
        self.add_route(route)
        veh = self.vehicle
        veh.add(
            vid,
            route.id,
            typeID=vtype,
            depart="now",
            departLane=str(route.lane_index),
            departSpeed=f"{max(speed, 0.0)}",
        )
        veh.moveToXY(
            vid,
            route.edges[0],
            route.lane_index,
            float(front[0]),
            float(front[1]),
            float(front[2]),
            EXACT_ON_ROUTE,
        )
        self.ids.append(vid)

    def observe(self, ids: list[str]) -> None:
        """Subscribe to the state of inserted vehicles ``ids``, for :meth:`read` (a vehicle
        inserted by :meth:`add` only after the step that realises it)."""
        for vid in ids:
            self.vehicle.subscribe(vid, self._vars)

    @property
    def _vars(self) -> tuple[int, ...]:
        ls = self.ls
        return (
            ls.VAR_POSITION,
            ls.VAR_ANGLE,
            ls.VAR_SPEED,
            ls.VAR_ACCELERATION,
            ls.VAR_ROAD_ID,
            ls.VAR_LANE_INDEX,
        )

    def move(self, ids: list[str], poses: np.ndarray) -> None:
        """Put vehicles ``ids`` at ``poses`` (m, 4: front x, y [m], compass angle [deg], speed
        [m/s]) at the next step: ``moveToXY`` to the exact position, mapped onto the vehicle's
        route (keepRoute=3; anywhere in the network, keepRoute=2, when that fails), and
        ``setSpeed`` (taken as it is in speed mode 0)."""
        veh = self.vehicle
        for k, vid in enumerate(ids):
            x, y, angle, v = (float(p) for p in poses[k])
            try:
                veh.moveToXY(vid, "", -1, x, y, angle, EXACT_ON_ROUTE)
            except self.ls.TraCIException:  # more than 100 m from its route
                veh.moveToXY(vid, "", -1, x, y, angle, EXACT_ANYWHERE)
            veh.setSpeed(vid, v)

    def step(self) -> None:
        """One SUMO step; raises :class:`SumoVehicleLost` when a vehicle left the simulation."""
        self._check_owner()
        sim = self.ls.simulation
        try:
            self.ls.simulationStep()
        except self.ls.TraCIException as exc:  # e.g. a subscribed vehicle that was removed
            self._lost(sim, f" ({exc})")
            raise
        if self.vehicle.getIDCount() != len(self.ids) or sim.getStartingTeleportNumber():
            self._lost(sim)

    def _lost(self, sim, detail: str = "") -> None:
        """Raise :class:`SumoVehicleLost` naming the vehicles gone (if any)."""
        present = set(self.vehicle.getIDList())
        gone = [v for v in self.ids if v not in present]
        teleported = list(sim.getStartingTeleportIDList())
        if gone or teleported:
            raise SumoVehicleLost(
                f"SUMO lost vehicles at t = {sim.getTime():.2f} s: missing {gone}, arrived "
                f"{list(sim.getArrivedIDList())}, teleported {teleported}{detail} (a vehicle at "
                "the end of its route arrives: raise env.sumo.exit_extension)"
            )

    def read(self, ids: list[str]) -> tuple[np.ndarray, list[str], list[int]]:
        """State after the last step of the observed vehicles ``ids`` (see :meth:`observe`).

        Returns:
            raw (m, 5): front x, y [m], compass angle [deg], speed [m/s], acceleration [m/s^2];
            the SUMO edge of each, and its lane index there.
        """
        ls, res = self.ls, self.vehicle.getAllSubscriptionResults()
        raw = np.empty((len(ids), 5))
        roads, lanes = [], []
        for k, vid in enumerate(ids):
            r = res[vid]
            raw[k, 0], raw[k, 1] = r[ls.VAR_POSITION]
            raw[k, 2], raw[k, 3] = r[ls.VAR_ANGLE], r[ls.VAR_SPEED]
            raw[k, 4] = r[ls.VAR_ACCELERATION]
            roads.append(r[ls.VAR_ROAD_ID])
            lanes.append(r[ls.VAR_LANE_INDEX])
        return raw, roads, lanes

    @property
    def time(self) -> float:
        """SUMO's clock [s]."""
        return float(self.ls.simulation.getTime())
