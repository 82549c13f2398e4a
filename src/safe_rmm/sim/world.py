"""The true world: vehicle states as a struct of arrays, physics substeps, collisions.

``World.step`` advances one control tick: HDV drivers pick their commands from the true state,
every vehicle's command goes through the truth model at each physics substep, and every substep
checks all pairs for overlap. A collision is recorded once at its onset (pair, time, relative
speed); the vehicles involved stay where they are and brake to a stop. Nothing is ever removed or
moved by hand.

The numba kernel :func:`~safe_rmm.sim.physics.tick` is that control tick for given commands
(crash braking, substeps, collision checks, then the lane geometry); ``World.step`` calls it once
per tick, and the fused closed loop (:mod:`safe_rmm.control.fused`) calls the same kernel inside
its own loop.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from safe_rmm.sim.drivers import HdvDrivers
from safe_rmm.sim.dynamics import VehicleConfig
from safe_rmm.sim.physics import advance_into, geometry, kinematics, tick
from safe_rmm.sim.road import Road

CAV, HDV = 0, 1
X, Y, PSI, V, ACC, PHI = range(6)


@dataclass(frozen=True)
class Collision:
    """One collision onset between vehicles ``i`` < ``j`` at ``time`` [s], ``rel_speed`` [m/s]."""

    i: int
    j: int
    time: float
    rel_speed: float


class World:
    """Mutable true state of one episode.

    Attributes:
        state: (n, 6) float64 — x, y [m], psi [rad], v [m/s], actual a [m/s^2], actual phi [rad].
        kind: (n,) CAV (0) or HDV (1).
        lane, s, d: (n,) current lane id, arc length and lateral offset on it [m].
        leader, gap: (n,) nearest vehicle ahead in the lane corridor (-1: none) and its gap [m].
        crashed: (n,) vehicles that have collided (they brake to a stop and stay).
        collisions: every collision onset so far.

    ``state``, ``lane``, ``crashed`` and ``touching`` are updated in place; the geometry arrays
    (``s``, ``d``, ``lane_heading``, ``leader``, ``gap``) are replaced by fresh ones each tick.
    """

    def __init__(
        self,
        road: Road,
        vehicle: VehicleConfig,
        state: np.ndarray,
        kind: np.ndarray,
        lane: np.ndarray,
        drivers: HdvDrivers,
        substep: float,
        lane_width: float,
    ) -> None:
        self.road, self.vehicle, self.drivers = road, vehicle, drivers
        self.state = np.array(state, dtype=np.float64, order="C")  # its own: the spawn stays
        self.kind = np.asarray(kind, dtype=np.int64)
        self.lane = np.asarray(lane, dtype=np.int64).copy()
        n = len(self.kind)
        self.length = np.full(n, vehicle.length)
        self.width = np.full(n, vehicle.width)
        self.substep, self.lane_width = substep, lane_width
        self.params = vehicle.truth_params()
        self.time = 0.0
        self.crashed = np.zeros(n, dtype=bool)
        self.collisions: list[Collision] = []
        self.touching = np.zeros((n, n), dtype=np.bool_)
        self.cav_idx = np.nonzero(self.kind == CAV)[0]
        self.hdv_idx = np.nonzero(self.kind == HDV)[0]
        self.cav_pos = np.full(n, -1, dtype=np.int64)  # world index -> CAV index (-1: HDV)
        self.cav_pos[self.cav_idx] = np.arange(len(self.cav_idx))
        self._cmds = np.zeros((n, 2))
        self._events = np.empty((0, 4))
        self.trace: list[np.ndarray] | None = None  # (n, 4) x, y, psi, v per substep, if on
        self.update_geometry()

    def start_trace(self) -> None:
        """Record every vehicle's true (x, y, psi, v) now and after every physics substep from
        here on (``trace``, one (n, 4) array each); the states are the same as without it."""
        self.trace = [self.state[:, :4].copy()]

    @property
    def n(self) -> int:
        return len(self.kind)

    def velocity(self) -> np.ndarray:
        """(n, 2) Cartesian velocity [m/s]."""
        return kinematics(self.state)[:, 2:].copy()

    def truth(self) -> np.ndarray:
        """(n, 4) true (x, y, vx, vy) [m, m/s]: what perception starts from."""
        return kinematics(self.state)

    def update_geometry(self) -> None:
        """Recompute Frenet coordinates on each vehicle's lane, and lane leaders."""
        road = self.road
        self.s, self.d, self.lane_heading, self.leader, self.gap = geometry(
            self.state,
            self.lane,
            self.length,
            self.width,
            road.pts,
            road.cum,
            road.offsets,
            self.lane_width,
        )

    def set_lane(self, i: int, lane: int) -> None:
        """Re-assign vehicle ``i`` to ``lane`` (a lane change); Frenet values follow at once."""
        self.lane[i] = lane
        self.update_geometry()

    def set_lanes(self, idx: np.ndarray, lanes: np.ndarray) -> None:
        """Re-assign vehicles ``idx`` (m,) to ``lanes`` (m,); Frenet values follow at once."""
        self.lane[idx] = lanes
        self.update_geometry()

    def n_substeps(self, duration: float) -> int:
        """Physics substeps in ``duration`` [s] (each at most ``substep``)."""
        return max(1, int(round(duration / self.substep)))

    def event_buffer(self, ticks: int, n_sub: int) -> np.ndarray:
        """A reusable (rows, 4) buffer big enough for ``ticks`` ticks of ``n_sub`` substeps."""
        rows = ticks * n_sub * self.n * self.n
        if self._events.shape[0] < rows:
            self._events = np.empty((rows, 4))
        return self._events

    def add_collisions(self, events: np.ndarray) -> list[Collision]:
        """Record the onsets ``events`` (rows, 4) a kernel found; returns them as records."""
        new = [Collision(int(r[0]), int(r[1]), float(r[2]), float(r[3])) for r in events]
        self.collisions.extend(new)
        return new

    def step(self, cav_commands: np.ndarray, duration: float) -> list[Collision]:
        """Advance ``duration`` [s] with CAV commands (n_cav, 2) held; returns new collisions."""
        cmds = self._cmds
        cmds[:] = 0.0
        cmds[self.cav_idx] = cav_commands
        if len(self.hdv_idx):
            cmds[self.hdv_idx] = self.drivers.commands(self)
        n_sub = self.n_substeps(duration)
        events, road = self.event_buffer(1, n_sub), self.road
        if self.trace is not None:
            k = self._traced_substeps(self.trace, cmds, duration, n_sub, events)
        else:
            k, self.s, self.d, self.lane_heading, self.leader, self.gap = tick(
                self.state,
                self.lane,
                cmds,
                self.crashed,
                self.touching,
                self.length,
                self.width,
                self.params,
                self.vehicle.a_min,
                self.time,
                duration,
                n_sub,
                road.pts,
                road.cum,
                road.offsets,
                self.lane_width,
                events,
                0,
            )
        self.time += duration
        return self.add_collisions(events[:k])

    def _traced_substeps(
        self,
        trace: list[np.ndarray],
        cmds: np.ndarray,
        duration: float,
        n_sub: int,
        events: np.ndarray,
    ) -> int:
        """:func:`~safe_rmm.sim.physics.tick`'s arithmetic one substep at a time, appending each
        state to ``trace`` (the world's; same states and onset times, bit for bit); returns the
        number of onsets."""
        for i in np.nonzero(self.crashed)[0]:
            cmds[i, 0], cmds[i, 1] = self.vehicle.a_min, 0.0
        dt, k = duration / n_sub, 0
        for step in range(n_sub):
            k_new = advance_into(
                self.state,
                cmds,
                self.params,
                dt,
                1,
                self.length,
                self.width,
                self.touching,
                self.time,
                events,
                k,
            )
            events[k:k_new, 2] = self.time + (step + 1) * dt  # the kernel's onset time
            k = k_new
            trace.append(self.state[:, :4].copy())
        for e in range(k):
            self.crashed[int(events[e, 0])] = self.crashed[int(events[e, 1])] = True
        self.update_geometry()
        return k
