"""Perception: what the CAVs know of the world at one instant, computed once per control tick.

Two channels, both from the truth of the same instant (DESIGN principle 5):

* **metric**: the noise model of :mod:`safe_rmm.env.noise` gives the error (n_cav, n, 4) on the
  (x, y, vx, vy) of every vehicle as each CAV perceives it (the CAV's own row is zero: the ego is
  exact); perceived = truth + error.
* **lane reports** (V2V / V2I): which lanes each vehicle may occupy. The paper's CAVs share
  "location, velocity, acceleration and lane detection (LD)" with their connected neighbours
  (Sec. III), and unconnected vehicles are "observed by agent i itself or shared by other agents
  or infrastructures". The noise models perturb locations and velocities; a lane report is a
  separate, discrete channel (a lane id, not a metric position), so it is taken as correct:

  - a vehicle is *centred* on a lane while its centre is within ``CENTRED`` of the lane's centre
    line, and the report then says so (band half-width ``CENTRED``); otherwise it is reported on
    the lane and its neighbour on that side, each with the band of the whole lane (half-width
    ``w/2 + MARGIN``): a lane change, or a vehicle straddling a lane boundary;
  - a CAV reports this itself (V2V: its lane and lane-change partner);
  - an HDV is map-matched by the roadside unit (V2I) to every lane whose centre line it is on
    (heading within ``HEADING_TOL``). On a shared approach that is every movement of that
    approach: an HDV's intended turn is never assumed.

  The robust controller intersects a vehicle's perceived error box with the band of its
  reported lanes (:func:`safe_rmm.control.lane_reports.report_bands`), which removes the lateral
  ambiguity of +-epsilon positions (more than a lane width) without trusting any perceived
  coordinate more than epsilon.

The truth stays with the world for physics, reward and collisions; the policy (observations) and
the controller (:class:`~safe_rmm.control.base.Scene`) both read the same :class:`Percept`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numba import njit

from safe_rmm.env.noise import NoiseModel
from safe_rmm.sim.road import Road, project_points
from safe_rmm.sim.world import CAV

CENTRED = 0.5  # [m] |d| up to which a vehicle is reported centred on its lane
MARGIN = 0.25  # [m] beyond half the lane width for an off-centre report
HEADING_TOL = 0.6  # [rad]


@dataclass(frozen=True)
class Percept:
    """What the CAVs know at one instant.

    Attributes:
        truth: (n, 4) true (x, y, vx, vy) [m, m/s] (for the ego rows and the critic only).
        error: (n_cav, n, 4) the noise model's error; own rows zero.
        perceived: (n_cav, n, 4) truth + error, as each CAV perceives every vehicle.
        reports: (n, n_lanes) lane reports (band half-widths [m], 0: not on that lane; see the
            module doc), or None when nobody reads them.
    """

    truth: np.ndarray
    error: np.ndarray
    perceived: np.ndarray
    reports: np.ndarray | None


class Perception:
    """The perception of one environment: its noise model and the channels someone reads.

    Args:
        noise: the uncertainty model (its stream advances once per :meth:`perceive`).
        reports: whether to make the lane reports (the controller or the observation reads
            them).
    """

    def __init__(self, noise: NoiseModel, reports: bool) -> None:
        self.noise, self.with_reports = noise, reports

    def reset(self, rng: np.random.Generator, world) -> None:
        """Start an episode on ``world`` with the noise stream ``rng``."""
        self.noise.reset(rng, world.cav_idx, world.n)
        self.noise.bind(world)

    def perceive(self, world) -> Percept:
        """Both channels at ``world.time``: one draw of the noise model."""
        error, truth = self.noise.error(world.time), world.truth()
        return Percept(truth, error, truth[None, :, :] + error, self._reports(world))

    def skip(self, times) -> None:
        """Advance the noise stream over instants ``times`` [s] whose perception nobody reads
        (the fused closed loop's inner ticks), as :meth:`perceive` would."""
        for t in times:
            self.noise.error(t)

    def relane(self, percept: Percept, world) -> Percept:
        """``percept`` with the lane reports of ``world`` after its lanes were re-assigned
        (the planner started a lane change: the CAV now reports its new lane)."""
        return replace(percept, reports=self._reports(world))

    def _reports(self, world) -> np.ndarray | None:
        return lane_reports(world) if self.with_reports else None


@njit(cache=True)
def _match(xy, psi, lane_of, is_cav, d, partner, pts, cum, offsets, widths, centred, margin, tol):
    """(n, n_lanes) band half-widths [m] (0: not on that lane); ``partner`` (n_lanes, 2) =
    (left, right) lane ids."""
    n, n_lanes = xy.shape[0], widths.shape[0]
    out = np.zeros((n, n_lanes))
    for j in range(n):
        if not is_cav[j]:
            for lane in range(n_lanes):
                a, b = offsets[lane], offsets[lane + 1]
                s, dd, h = project_points(xy[j : j + 1], pts[a:b], cum[a:b])
                dh = (psi[j] - h[0] + np.pi) % (2.0 * np.pi) - np.pi
                if -1.0 <= s[0] <= cum[b - 1] + 1.0 and abs(dd[0]) <= centred and abs(dh) < tol:
                    out[j, lane] = centred
        if abs(d[j]) <= centred:
            out[j, lane_of[j]] = centred
            continue
        out[j, lane_of[j]] = 0.5 * widths[lane_of[j]] + margin
        side = partner[lane_of[j], 0] if d[j] > 0.0 else partner[lane_of[j], 1]
        if side >= 0:
            out[j, side] = 0.5 * widths[side] + margin
        elif abs(d[j]) > 0.5 * widths[lane_of[j]] + margin:
            out[j, :] = 0.0  # off every band of its lane: no report (the box stays whole)
    return out


def lane_reports(world) -> np.ndarray:
    """(n, n_lanes) band half-widths [m] of the lanes each vehicle is reported on (0: not; a
    row of zeros: no report), from the world's truth (module doc)."""
    road: Road = world.road
    partner, widths = _lane_tables(road)
    return _match(
        np.ascontiguousarray(world.state[:, :2]),
        world.state[:, 2].copy(),
        world.lane,
        world.kind == CAV,
        world.d,
        partner,
        road.pts,
        road.cum,
        road.offsets,
        widths,
        CENTRED,
        MARGIN,
        HEADING_TOL,
    )


_TABLES: dict[int, tuple] = {}


def _lane_tables(road: Road) -> tuple[np.ndarray, np.ndarray]:
    """Cached (n_lanes, 2) (left, right) neighbour ids and (n_lanes,) widths of ``road``."""
    hit = _TABLES.get(id(road))
    if hit is None or hit[0] is not road:
        partner = np.array([[ln.left, ln.right] for ln in road.lanes], dtype=np.int64)
        widths = np.array([ln.width for ln in road.lanes], dtype=float)
        hit = _TABLES[id(road)] = (road, partner, widths)
    return hit[1], hit[2]
