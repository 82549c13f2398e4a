"""Which vehicles a CAV is constrained against (paper cases i-iii), from PERCEIVED states only.

For one CAV with exact own state and the perceived (x, y, vx, vy) of the others, with error
bound ``eps`` on each component:

* (i) ``PRECEDING``: ahead (perceived arc length on the ego lane) within ``ahead_range``, not
  robustly oncoming, and whose error box can reach the ego's corridor (the ego's lane widened by
  half a body, stretched to the ego's own lateral position during a lane change; a lane band
  around the ego where it is while a change is held). Candidates
  beyond the nearest one that is *surely* in the corridor are shielded by it and dropped.
  Its barrier is evaluated for the in-path hypothesis: lateral offset 0 (the authors'
  ``y_j := y_i``) and longitudinal distance at least the contact distance ``l cos(alpha) + w``
  now (closer, the bodies would already overlap), then the constant-velocity tube.
  A vehicle ahead on a lane diverging from the ego's (past the split of a shared approach) is
  case (i) until that lane is ``MERGE_APART`` from the ego's (:mod:`~safe_rmm.control.diverges`).
* (ii) ``LANE_FRONT`` / ``LANE_REAR`` while a lane change is under way (``Reference.d0 != 0``):
  the vehicles ahead / behind (``rear_range``) that can be in the target lane.
* (iii) ``CROSSING``: vehicles whose box is consistent with a lane that crosses or merges with
  the ego's lane (position within the lane, velocity not robustly against it), where neither
  has passed the conflict point (robustly for the other). If the ego can no longer stop before
  the conflict zone it is *committed*: it drops the constraint of a vehicle it can clear the
  zone ahead of in the worst case (:func:`~safe_rmm.control.commitment.cross_ahead_ok`) and
  hurries through; the others' constraints stay. Before that, an ego that yields to a
  crossing HDV it cannot clear the zone ahead of stops before the zone while it still can
  (``cross_yield``; a virtual stop as below, at the zone's geometric start,
  :func:`~safe_rmm.control.crossings.zone_edge`, which on shallow crossings lies before the
  commitment point ``s_e - clr``), so that it does not keep the ellipse until it can neither
  stop nor clear.
  A *merge* is different: after it the other follows on the shared lane, and an HDV that does
  not react (a red-light runner) rear-ends an ego that merged too close in front. So before it
  commits, the ego may merge ahead of an HDV only if :mod:`~safe_rmm.control.merges` (the
  worst-case arrival of the HDV, the ego at a pessimistic speed profile) leaves a safe gap; else a
  virtual stop (an exact, standing point on the ego lane, ``index = -1``) makes it stop before
  the merge zone until the HDV has gone through.
  Between CAVs (``cav_priority``), the lower world index goes first unless the
  other CAV reports (V2V, a one-bit message, not a perceived state) that it is committed.

At most ``max_neighbours`` are kept, the smallest worst-case barrier first.

Lane reports (made by :func:`safe_rmm.env.perception.lane_reports`, a perception channel;
used through :mod:`safe_rmm.control.lane_reports`; ``BarrierConfig.lane_reports``): where a
vehicle's lanes are reported, its lateral offset interval is the intersection of the perceived
box with the band of those lanes (:func:`_clip_to_reports`), and case (iii) takes it on exactly
the lanes it is reported on. The error box stays as it is along the lane and for the velocity.
With ``BarrierConfig.clear_bits``, a CAV that says it is outside the stretch of its lane near
the ego's (:mod:`~safe_rmm.control.clear_bits`) has that stretch left out of its band, and
case (iii) counts it past the conflict once its box reaches past the stretch.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from safe_rmm.control.barrier import worst_barrier
from safe_rmm.control.barrier_config import (
    CROSSING,
    LANE_REAR,
    PRECEDING,
    VERTEX,
    BarrierConfig,
    CaseParams,
)
from safe_rmm.control.crossings import mark_crossings
from safe_rmm.control.diverges import mark_diverges
from safe_rmm.control.lane_reports import centre_point, no_gaps, report_bands
from safe_rmm.control.select_kernels import (
    ROW_WIDTH,
    Body,
    EgoRow,
    lane_heading_at,
    lane_marks,
    neighbour_intervals,
    reported_forward,
    reported_rows,
)
from safe_rmm.control.selection_inputs import EgoView, Marks, Seen, SelectContext, constants
from safe_rmm.sim.road import Road
from safe_rmm.sim.world import CAV


@dataclass
class Neighbour:
    """One constrained vehicle: world ``index``, ``case``, its ellipse, perceived ``z`` (4,)."""

    index: int
    case: int
    params: CaseParams
    z: np.ndarray
    fixed_speed: float = -1.0  # >= 0: scale by this speed (rear case), else by the ego speed
    exact: bool = False  # a map point (virtual stop): no perception error
    forward: bool = True  # ``no_reverse`` applies: it is not reported against the ego's way

    @property
    def virtual(self) -> bool:
        """True for a virtual stop (not a vehicle)."""
        return self.index < 0


@dataclass
class Selection:
    """The constrained vehicles of one CAV, with the barrier frame of this tick.

    ``theta`` is the ego lane's heading at the ego [rad], ``origin`` the ego position (2,) [m];
    ``hurry`` is True when the ego is committed to cross ahead of someone.
    """

    theta: float
    origin: np.ndarray
    neighbours: list[Neighbour] = field(default_factory=list)
    hurry: bool = False
    contact: float = 3.05  # smallest non-overlapping centre distance in the ego's path [m]

    def frame(self, xy: np.ndarray) -> np.ndarray:
        """World points (..., 2) -> frame coordinates (..., 2) relative to ``origin``."""
        c, s = np.cos(self.theta), np.sin(self.theta)
        d = np.asarray(xy) - self.origin
        return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], -1)

    def intervals(self, times: np.ndarray, eps, no_reverse: bool = True) -> np.ndarray:
        """(m, len(times), 4) frame intervals (lo_l, hi_l, lo_t, hi_t) of each neighbour [m].

        Constant-velocity prediction of the box ``z_hat +- eps``: position half-widths ``E_p`` and
        velocity half-widths ``E_v`` mapped to the frame (exact for an axis-aligned frame, the
        enclosing box otherwise); with ``no_reverse``, vehicles travelling the ego's way
        (:attr:`Neighbour.forward`, not case iii) never move backward.
        """
        args = (np.asarray(times, dtype=float), np.asarray(eps, dtype=float), bool(no_reverse))
        return neighbour_intervals(self.packed(), self.frame_params(), *args)

    def packed(self, k: int | None = None) -> np.ndarray:
        """The first ``k`` (default all) neighbours as rows (k, ROW_WIDTH), the columns named
        in :mod:`~safe_rmm.control.select_kernels` (``ROW_*``)."""
        nbs = self.neighbours[:k]
        rows = np.empty((len(nbs), ROW_WIDTH))
        for j, nb in enumerate(nbs):
            p = nb.params
            rows[j, :4] = nb.z[:4]
            rows[j, 4:] = (nb.case, nb.exact, nb.forward, p.a, p.b, p.v0, nb.fixed_speed)
        return rows

    def frame_params(self) -> tuple[float, float, float, float]:
        """The barrier frame for a kernel: (theta [rad], origin x, origin y [m], contact [m])."""
        return float(self.theta), float(self.origin[0]), float(self.origin[1]), float(self.contact)

    def worst_values(self, x_i: np.ndarray, eps, mode: int = VERTEX) -> np.ndarray:
        """(m,) worst-case barrier of each neighbour at ego state ``x_i`` (4,) now."""
        r = self.frame(x_i[:2])
        iv = self.intervals(np.zeros(1), eps)[:, 0]
        return np.array(
            [
                worst_barrier(
                    r[0],
                    r[1],
                    x_i[3],
                    *iv[n],
                    nb.params.a,
                    nb.params.b,
                    nb.params.v0,
                    nb.fixed_speed,
                    mode,
                )[0]
                for n, nb in enumerate(self.neighbours)
            ]
        )


def select(ego: EgoView, seen: Seen, ctx: SelectContext) -> Selection:
    """Constrained vehicles of one CAV (module doc): the ego's exact ``ego`` view, what it
    perceives and is told (``seen``: the reports used per ``ctx.barrier.lane_reports``), the
    road and configs ``ctx``."""
    road, cfg, lane = ctx.road, ctx.barrier, ego.lane
    others, reports, eps = seen.others, seen.reports, cfg.epsilon
    ln = road.lanes[lane]
    sel = Selection(lane_heading_at(ln.points, ln.cum_s, ego.s), np.asarray(ego.state[:2], float))
    sel.contact = constants(cfg).contact
    case, used = marks = _lane_marks(ego, seen, ctx)
    sel.hurry, stop = mark_crossings(ego, seen, ctx, marks)
    for j, cj in enumerate(case.tolist()):
        if cj < 0:
            continue
        fixed = -1.0
        if cj == LANE_REAR:
            fixed = float(np.hypot(abs(others[j, 2]) + eps[2], abs(others[j, 3]) + eps[3]))
        forward = (
            cj == CROSSING
            or used is None
            or not used[j]
            or _reported_forward(road, lane, sel.theta, others[j, :2], reports[j])
        )
        z = np.asarray(others[j, :4], dtype=float)
        sel.neighbours.append(Neighbour(j, cj, cfg.case(cj), z, fixed, forward=bool(forward)))
    keep = cfg.max_neighbours - (stop < np.inf)
    if len(sel.neighbours) > keep:
        order = np.argsort(sel.worst_values(np.asarray(ego.state[:4], float), eps, cfg.mode))
        sel.neighbours = [sel.neighbours[n] for n in order[:keep]]
    if stop < np.inf:
        sel.neighbours.insert(0, _virtual_stop(road, lane, stop, cfg))
    return sel


def _lane_marks(ego: EgoView, seen: Seen, ctx: SelectContext) -> Marks:
    """Cases (i) and (ii) of every vehicle on the ego lane (shielded), and whose lane reports
    are used (their offset intervals cut by the reported bands first); with
    ``cfg.diverge_follow`` also the vehicles ahead on a lane diverging from the ego's
    (:mod:`~safe_rmm.control.diverges`)."""
    road, cfg, lane, const = ctx.road, ctx.barrier, ego.lane, constants(ctx.barrier)
    used = _reported(seen.reports, seen.kind, cfg)
    case = lane_marks(
        np.asarray(seen.others, dtype=float),
        seen.reports,
        used,
        (road.pts, road.cum, road.offsets, const.radius, bool(cfg.box_corners)),
        int(lane),
        const.eps,
        EgoRow(int(ego.index), float(ego.s), float(ego.d), bool(ego.changing)),
        Body(float(road.lanes[lane].width), *const.body),
        no_gaps(len(seen.kind)) if seen.gaps is None else seen.gaps,
    )
    marks = Marks(case, used)
    if cfg.diverge_follow:
        mark_diverges(ego, seen, ctx, marks)
    return marks


def _reported(
    reports: np.ndarray | None, kind: np.ndarray, cfg: BarrierConfig
) -> np.ndarray | None:
    """(n,) bool: whose lane reports are used (``cfg.lane_reports``), or None for nobody."""
    if reports is None or cfg.lane_reports == "none":
        return None
    return reported_rows(reports, kind, -1 if cfg.lane_reports == "all" else CAV)


def _reported_forward(
    road: Road, lane: int, theta: float, xy: np.ndarray, report: np.ndarray
) -> bool:
    """Does every lane a vehicle at ``xy`` (2,) is reported on (``report`` (n_lanes,)) run the
    ego's way there: the ego ``lane`` itself, or a lane whose heading at the vehicle's
    projection is within 90 degrees of the frame heading ``theta`` [rad]?

    Only such a vehicle may be assumed never to move backward along the frame
    (``BarrierConfig.no_reverse``); an oncoming vehicle whose velocity error makes it look
    possibly along keeps its approach in the prediction.
    """
    pts, cum, offsets = road.pts, road.cum, road.offsets
    return bool(
        reported_forward(float(xy[0]), float(xy[1]), report, lane, theta, pts, cum, offsets)
    )


def _clip_to_reports(
    road: Road,
    lane: int,
    others: np.ndarray,
    reports: np.ndarray,
    used: np.ndarray,
    d: np.ndarray,
    ed: np.ndarray,
    eps,
    step: float = 1.0,
    gaps: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Perceived offsets ``d`` +- ``ed`` on ``lane`` (n,) intersected with the reported bands.

    For each reported lane L of vehicle j, the centre line of L is sampled every ``step`` m
    within the error radius plus the report's half-width of j's perceived position projected
    on L and projected on the ego lane; the band is that offset range widened by the report's
    half-width and the sampling slack; ``gaps`` (n, 3): the arcs of a lane where a CAV is
    known not to be (the kernel's doc). An empty
    intersection (a report inconsistent with the perception) keeps the perceived interval.
    (:func:`safe_rmm.control.lane_reports.report_bands`.) :func:`select` runs the same steps
    inside :func:`~safe_rmm.control.select_kernels.lane_marks`; this is their tested form.
    """
    lo, hi = d - ed, d + ed
    report_bands(
        np.ascontiguousarray(others[:, :2]),
        reports,
        used,
        lo,
        hi,
        lane,
        road.pts,
        road.cum,
        road.offsets,
        float(np.hypot(eps[0], eps[1])),
        step,
        no_gaps(len(d)) if gaps is None else gaps,
    )
    return 0.5 * (lo + hi), 0.5 * (hi - lo)


def _virtual_stop(road: Road, lane: int, stop: float, cfg: BarrierConfig) -> Neighbour:
    """A standing, exact point on ``lane`` that holds the ego centre behind arc length ``stop``.

    The preceding ellipse keeps the ego at least ``a v0`` behind a standing point, so the point
    sits that far past ``stop``.
    """
    p, ln = cfg.preceding, road.lanes[lane]
    x, y = centre_point(ln.points, ln.cum_s, float(stop + p.a * p.v0))  # Lane.position's
    return Neighbour(-1, PRECEDING, p, np.array([x, y, 0.0, 0.0]), exact=True)
