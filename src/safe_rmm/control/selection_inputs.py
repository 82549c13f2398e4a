"""What the neighbour selection of one CAV is given, as three small records.

:func:`safe_rmm.control.neighbours.select` and its case (iii) pass
:func:`safe_rmm.control.crossings.mark_crossings` read the ego's exact view of itself
(:class:`EgoView`), what it perceives of the others and is told by them (:class:`Seen`), and the
fixed context of the tick (:class:`SelectContext`: road, barrier and vehicle configs). Grouped
this way, a caller names each quantity once instead of passing fourteen in a row. Case (iii)
adds two: a :class:`Conflict` of the ego lane with another lane and the worst-case
:class:`Approach` of a vehicle on that lane.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from safe_rmm.control.barrier_config import BarrierConfig
from safe_rmm.sim.dynamics import VehicleConfig
from safe_rmm.sim.road import Lane, Road

ON_CENTRE = 0.5
"""[m] A CAV within this of its lane's centre line is on the lane: no lane change is under way
(``EgoView.changing``), and a held change's band is the lane's own (case ii)."""


@dataclass(frozen=True, slots=True)
class EgoView:
    """The ego CAV, known exactly, placed on the lane it is selected on."""

    state: np.ndarray  # (>= 4,) exact own state (x, y, psi, v, ...) [m, m, rad, m/s]
    index: int  # its world index (its own row of the perceived states is ignored)
    lane: int  # the lane it is selected on (a lane change's target lane when trying one)
    s: float  # arc length on ``lane`` [m]
    d: float  # lateral offset from ``lane``'s centre line [m]
    changing: bool  # a lane change is under way (case ii applies; off-centre by ``ON_CENTRE``)

    @property
    def v(self) -> float:
        """Its speed [m/s] (``state[3]``)."""
        return float(self.state[3])


class Seen(NamedTuple):
    """What the ego perceives of the other vehicles and is told by them (V2V / V2I)."""

    others: np.ndarray  # (n, 4) perceived (x, y, vx, vy) of every vehicle [m, m/s]
    kind: np.ndarray  # (n,) CAV / HDV (:data:`safe_rmm.sim.world.CAV`)
    commits: dict[int, frozenset[int]] | None = None  # world index of a CAV -> lanes it is
    # committed to (:func:`~safe_rmm.control.commitment.committed_lanes`); None: nobody
    reports: np.ndarray | None = None  # (n, n_lanes) lane-report band half-widths [m] (0: not
    # on that lane; used per ``BarrierConfig.lane_reports``), or None: no reports
    priority: np.ndarray | None = None  # (n,) intent levels of the CAV order
    # (:mod:`safe_rmm.control.order`), or None for the index rule
    gaps: np.ndarray | None = None  # (n, 3) (lane, lo, hi): arcs of its lane where a CAV
    # says it is not (:mod:`safe_rmm.control.clear_bits`; lane -1: none), or None


class SelectContext(NamedTuple):
    """The fixed context of a selection: the road and the configs it is made with."""

    road: Road
    barrier: BarrierConfig  # the selection's barrier config (epsilon 0 for a non-robust one)
    vehicle: VehicleConfig  # braking and actuator lag of the ego (commitment)


class Marks(NamedTuple):
    """The per-vehicle state of one selection pass that case (iii) reads and extends."""

    case: np.ndarray  # (n,) int64 case of each vehicle so far (-1: none); updated in place
    used: np.ndarray | None  # (n,) bool: whose lane reports are used, or None for nobody


class Conflict(NamedTuple):
    """A conflict of a lane with another lane (:func:`~safe_rmm.control.road_conflicts.
    lane_conflicts`)."""

    other: int  # the other lane
    s_e: float  # arc length of the conflict point on this lane [m]
    s_o: float  # arc length of the conflict point on the other lane [m]
    wait: float  # a merge's wait point on this lane [m] (:func:`~safe_rmm.control.merges.
    # merge_wait`); NaN for a crossing


class Approach(NamedTuple):
    """The worst case of a vehicle approaching a conflict on its lane: it does not react."""

    s: float  # arc length of its error box's end nearest the conflict, on its lane [m]
    v: float  # its fastest perceived speed along its lane [m/s], kept constant


def hurry_cap(lane: Lane, s: float, end: float, cfg: BarrierConfig) -> float:
    """The top speed [m/s] an ego hurrying from ``s`` to ``end`` [m] on ``lane`` is assumed to
    reach: the lane's speed limit, capped by the curve speed ``sqrt(merge_lat_accel / kappa)``
    of the largest curvature from ``s - 2``."""
    k = lane.max_curvature(s - 2.0, end)
    return min(lane.speed_limit, float(np.sqrt(cfg.merge_lat_accel / k)) if k > 1e-6 else np.inf)


class Constants(NamedTuple):
    """What the selection derives from its :class:`~safe_rmm.control.barrier_config.BarrierConfig`,
    computed once per config object (:func:`constants`)."""

    eps: np.ndarray  # (4,) the error bounds ``epsilon`` as an array [m, m, m/s, m/s]
    radius: float  # the position error radius hypot(eps_x, eps_y) [m]
    contact: float  # smallest non-overlapping centre distance in the ego's path [m]
    cross: tuple  # (eps, zone_clear, cross_range, merge_accel, merge_lat_accel, box_corners,
    # commit_spare): the ``cfg``
    # of :func:`~safe_rmm.control.crossing_kernels.crossing_candidates`
    body: tuple  # (width, length, ahead_range, rear_range) [m]: the ``body`` of
    # :func:`~safe_rmm.control.select_kernels.lane_marks` after the lane width


_CONSTANTS: dict[int, tuple[BarrierConfig, Constants]] = {}


def constants(cfg: BarrierConfig) -> Constants:
    """The :class:`Constants` of ``cfg``, cached per config object (configs are frozen; a
    few recent ones are kept: a non-robust controller copies its config per selection)."""
    hit = _CONSTANTS.get(id(cfg))
    if hit is not None and hit[0] is cfg:
        return hit[1]
    if len(_CONSTANTS) >= 16:
        _CONSTANTS.clear()
    eps = np.asarray(cfg.epsilon, dtype=float)
    clr, rng, acc, lat = cfg.zone_clear, cfg.cross_range, cfg.merge_accel, cfg.merge_lat_accel
    spare = float(cfg.commit_spare)
    out = Constants(
        eps,
        float(np.hypot(eps[0], eps[1])),
        0.5 * cfg.length * np.cos(cfg.preceding.ego_heading_max) + 0.5 * cfg.width,
        (eps, float(clr), float(rng), float(acc), float(lat), bool(cfg.box_corners), spare),
        (float(cfg.width), float(cfg.length), float(cfg.ahead_range), float(cfg.rear_range)),
    )
    _CONSTANTS[id(cfg)] = (cfg, out)
    return out
