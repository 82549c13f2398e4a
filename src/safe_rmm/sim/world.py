"""The true world: vehicle states as a struct of arrays, physics substeps, collisions.

``World.step`` advances one control tick: HDV drivers pick their commands from the true state,
every vehicle's command goes through the truth model at each physics substep, and every substep
checks all pairs for overlap. A collision is recorded once at its onset (pair, time, relative
speed); the vehicles involved stay where they are and brake to a stop. Nothing is ever removed or
moved by hand.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from safe_rmm.sim.collision import rect_overlap
from safe_rmm.sim.drivers import HdvDrivers
from safe_rmm.sim.dynamics import VehicleConfig, truth_substep
from safe_rmm.sim.road import Road, project_on_lanes
from safe_rmm.sim.tracking import lane_leaders

CAV, HDV = 0, 1
X, Y, PSI, V, ACC, PHI = range(6)


@dataclass(frozen=True)
class Collision:
    """One collision onset between vehicles ``i`` < ``j`` at ``time`` [s], ``rel_speed`` [m/s]."""

    i: int
    j: int
    time: float
    rel_speed: float


@njit(cache=True)
def advance(state, cmds, params, dt, n_sub, length, width, touching, t0):
    """Integrate ``n_sub`` substeps of ``dt`` in place; returns collision onsets (k, 4).

    Args:
        state: (n, 6) true states (x, y, psi, v, a, phi), modified in place.
        cmds: (n, 2) commands (a, phi), held over the substeps.
        touching: (n, n) bool, pairs overlapping after the previous substep, updated in place.
        t0: simulation time at the start [s].

    Returns:
        (k, 4) rows (i, j, time, relative speed) for pairs that started to overlap.
    """
    n = state.shape[0]
    events = np.empty((n * n * n_sub, 4))
    k = 0
    for step in range(n_sub):
        for i in range(n):
            truth_substep(state, i, cmds[i, 0], cmds[i, 1], params, dt)
        t = t0 + (step + 1) * dt
        for i in range(n):
            for j in range(i + 1, n):
                hit = rect_overlap(state[i, 0], state[i, 1], state[i, 2], length[i], width[i],
                                   state[j, 0], state[j, 1], state[j, 2], length[j], width[j])
                if hit and not touching[i, j]:
                    dvx = state[i, 3] * np.cos(state[i, 2]) - state[j, 3] * np.cos(state[j, 2])
                    dvy = state[i, 3] * np.sin(state[i, 2]) - state[j, 3] * np.sin(state[j, 2])
                    events[k, 0], events[k, 1], events[k, 2] = i, j, t
                    events[k, 3] = np.hypot(dvx, dvy)
                    k += 1
                touching[i, j] = hit
    return events[:k]


class World:
    """Mutable true state of one episode.

    Attributes:
        state: (n, 6) float64 — x, y [m], psi [rad], v [m/s], actual a [m/s^2], actual phi [rad].
        kind: (n,) CAV (0) or HDV (1).
        lane, s, d: (n,) current lane id, arc length and lateral offset on it [m].
        leader, gap: (n,) nearest vehicle ahead in the lane corridor (-1: none) and its gap [m].
        crashed: (n,) vehicles that have collided (they brake to a stop and stay).
        collisions: every collision onset so far.
    """

    def __init__(self, road: Road, vehicle: VehicleConfig, state: np.ndarray, kind: np.ndarray,
                 lane: np.ndarray, drivers: HdvDrivers, substep: float, lane_width: float) -> None:
        self.road, self.vehicle, self.drivers = road, vehicle, drivers
        self.state = np.ascontiguousarray(state, dtype=np.float64)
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
        self.update_geometry()

    @property
    def n(self) -> int:
        return len(self.kind)

    def velocity(self) -> np.ndarray:
        """(n, 2) Cartesian velocity [m/s]."""
        v, psi = self.state[:, V], self.state[:, PSI]
        return np.stack([v * np.cos(psi), v * np.sin(psi)], axis=1)

    def update_geometry(self) -> None:
        """Recompute Frenet coordinates on each vehicle's lane, and lane leaders."""
        road = self.road
        self.s, self.d, self.lane_heading = project_on_lanes(
            self.state[:, :2], self.lane, road.pts, road.cum, road.offsets)
        self.leader, self.gap = lane_leaders(self.state, self.lane, self.s, self.length,
                                             self.width, road.pts, road.cum, road.offsets,
                                             self.lane_width, 100.0)

    def set_lane(self, i: int, lane: int) -> None:
        """Re-assign vehicle ``i`` to ``lane`` (a lane change); Frenet values follow at once."""
        self.lane[i] = lane
        self.update_geometry()

    def step(self, cav_commands: np.ndarray, duration: float) -> list[Collision]:
        """Advance ``duration`` [s] with CAV commands (n_cav, 2) held; returns new collisions."""
        cmds = np.zeros((self.n, 2))
        cmds[self.cav_idx] = cav_commands
        if len(self.hdv_idx):
            cmds[self.hdv_idx] = self.drivers.commands(self)
        cmds[self.crashed, 0] = self.vehicle.a_min
        cmds[self.crashed, 1] = 0.0
        n_sub = max(1, int(round(duration / self.substep)))
        rows = advance(self.state, cmds, self.params, duration / n_sub, n_sub, self.length,
                       self.width, self.touching, self.time)
        self.time += duration
        new = [Collision(int(r[0]), int(r[1]), float(r[2]), float(r[3])) for r in rows]
        for c in new:
            self.crashed[[c.i, c.j]] = True
        self.collisions.extend(new)
        self.update_geometry()
        return new
