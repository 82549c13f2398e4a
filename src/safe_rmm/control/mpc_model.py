"""What both MPC-CBF controllers share: config and the per-tick problem data.

The prediction model is the discretised bicycle of :mod:`~safe_rmm.control.mpc_bicycle`;
positions are relative to the ego's position at the tick.

:func:`prepare` freezes everything that does not depend on the decision for this tick: the
neighbour intervals (robust CV predictions) in their constraint slots
(:mod:`~safe_rmm.control.mpc_slots`), the reference points on the lane along the nominal
trajectory (previous plan, shifted), the reference speed profile, the pursuit headings and the
speed-dependent steering bound (:mod:`~safe_rmm.control.mpc_nominal`). The QP (SQP iterations)
and the NLP then solve the same problem.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, NamedTuple

import numpy as np
from numba import njit
from pydantic import Field

from safe_rmm.config import Frozen
from safe_rmm.control.barrier_config import STOP, BarrierConfig
from safe_rmm.control.base import Reference
from safe_rmm.control.mpc_bicycle import rollout
from safe_rmm.control.mpc_layout import QpData
from safe_rmm.control.mpc_nominal import nominal, speed_profile, stage_refs
from safe_rmm.control.mpc_slots import cbf_values, fill_slots, slot_count
from safe_rmm.control.neighbours import Selection
from safe_rmm.control.select_kernels import ROW_CASE, ROW_ELLIPSE, ROW_FIXED, neighbour_intervals
from safe_rmm.sim.dynamics import VehicleConfig
from safe_rmm.sim.road import Road


class MpcConfig(Frozen):
    """Horizon, weights (on normalised quantities), CLF rates and solver settings."""

    horizon: int = Field(10, ge=1, le=40, description="N stages (N = 1: the authors' one step)")
    dt: float = Field(0.1, gt=0, description="stage length [s]")
    sqp_iters: int = Field(1, ge=1, le=10, description="linearise-and-solve iterations per tick")
    robust: bool = Field(True, description="False: epsilon = 0 (the non-robust 'mpc')")
    w_accel: float = Field(1.0, ge=0, description="((a - a_ref) / a_max)^2")
    w_steer: float = Field(0.05, ge=0, description="(phi / steer_max)^2")
    w_daccel: float = Field(0.2, ge=0, description="(delta a / a_max)^2 per stage")
    w_dsteer: float = Field(2.0, ge=0, description="(delta phi / steer_max)^2 per stage")
    w_lat: float = Field(1.0, ge=0, description="((d - d_ref) / lat_scale)^2")
    lat_scale: float = Field(0.5, gt=0, description="lateral error normaliser [m]")
    w_terminal: float = Field(3.0, ge=0, description="multiplier of the last stage's w_lat")
    w_clf_v: float = Field(0.05, ge=0, description="(e_v / clf_v_scale)^2, speed CLF slack")
    w_clf_psi: float = Field(1.0, ge=0, description="(e_psi / clf_psi_scale)^2, heading CLF slack")
    clf_v_scale: float = Field(10.0, gt=0, description="[m^2/s^3]")
    clf_psi_scale: float = Field(0.5, gt=0, description="[rad^2/s]")
    clf_rate_v: float = Field(1.0, gt=0, description="speed CLF rate eta_v [1/s]")
    clf_rate_psi: float = Field(3.0, gt=0, description="heading CLF rate eta_psi [1/s]")
    w_vcap: float = Field(100.0, ge=0, description="quadratic weight of v above v_ref [s^2/m^2]")
    w_vcap_lin: float = Field(10.0, ge=0, description="linear weight of v above v_ref [s/m]")
    heading_bound: bool = Field(
        True,
        description="hard |psi - lane heading| <= the barrier's "
        "ego_heading_max - heading_margin in the plan: the heading "
        "error the ellipses' coverage assumes",
    )
    heading_margin: float = Field(
        0.08,
        ge=0,
        description="[rad] kept below ego_heading_max "
        "for what the plan's model misses (steering lag)",
    )
    lat_accel_max: float = Field(10.0, gt=0, description="|phi| <= a_lat L / v^2 [m/s^2]")
    decel_ref: float = Field(3.0, gt=0, description="reference deceleration above v_ref")
    solver: Literal["osqp", "daqp"] = Field(
        "daqp",
        description="QP solver of robust_mpc: daqp (the QP condensed to the inputs and "
        "slacks, dense active set, exact, warm-started) or osqp (the sparse QP, the reference)",
    )
    fallback: Literal["brake", "first_stage", "soft_later"] = Field(
        "brake",
        description="after an infeasible QP: brake (full braking in lane), or first solve "
        "with the barriers hard for the first stage only and their later stages dropped "
        "(first_stage) or softened (soft_later), then brake (robust_mpc, control/fallback.py)",
    )
    daqp_iter_limit: int = Field(1000, ge=1, description="DAQP active-set iteration limit")
    osqp_eps: float = Field(1e-3, gt=0, description="OSQP eps_abs = eps_rel")
    osqp_max_iter: int = Field(400, ge=10, description="OSQP iteration limit")
    osqp_rho: float = Field(1.0, gt=0, description="OSQP initial rho")
    osqp_scaling: int = Field(
        2,
        ge=0,
        description="OSQP Ruiz scaling iterations (each matrix "
        "update rescales: 2 is cheaper than 10 and converges as fast)",
    )
    osqp_rho_interval: int = Field(0, ge=0, description="OSQP adaptive rho interval (0: auto)")
    osqp_rho_tolerance: float = Field(
        2.0,
        ge=1,
        description="OSQP adapts rho when the estimate "
        "differs by this factor (2: ~17% fewer iterations than 5)",
    )
    osqp_check_every: int = Field(5, ge=1, description="OSQP termination check interval")
    cbf_tol: float = Field(0.02, ge=0, description="allowed violation of the nonlinear DT-CBF")
    ipopt_max_iter: int = Field(200, ge=5, description="IPOPT iteration limit (nmpc)")


@dataclass
class ProblemData:
    """Everything one tick's MPC problem needs (shapes with N stages and m neighbour slots).

    The last slot is the stopping-distance barrier when ``BarrierConfig.stopping`` is on.
    x0 (4,) relative initial state; u_cur (2,) actual (a, phi); ubar (N, 2) nominal inputs;
    xbar (N + 1, 4) nominal states; refs (N + 1, 6) from
    :func:`~safe_rmm.control.mpc_nominal.stage_refs`; vref (N + 1,) reference speeds, aref (N,)
    reference accelerations, vcap [m/s]; phimax (N,) steering bound;
    iv (m, N + 1, 4) frame intervals; par (m, 5) ellipse parameters; active (m,) slot in use;
    cth, sth frame rotation; b0 (m,) worst-case barrier now; shift (m,) recovery level
    min(0, b_0); bounds of a.
    """

    x0: np.ndarray
    u_cur: np.ndarray
    ubar: np.ndarray
    xbar: np.ndarray
    refs: np.ndarray
    vref: np.ndarray
    aref: np.ndarray
    vcap: float
    phimax: np.ndarray
    iv: np.ndarray
    par: np.ndarray
    active: np.ndarray
    cth: float
    sth: float
    shift: np.ndarray
    a_min: float
    a_max: float
    selection: Selection | None = None
    b0: np.ndarray | None = None

    def qp_data(self) -> QpData:
        """The arrays a QP kernel reads (:class:`~safe_rmm.control.mpc_layout.QpData`)."""
        return QpData(*(getattr(self, name) for name in QpData._fields))

    def plan_check(self, us: np.ndarray, dt: float, wb: float, gamma: float) -> PlanCheck:
        """The nonlinear DT-CBF of the true model under inputs ``us`` (N, 2) (:func:`_check`)."""
        xs = (self.x0, us, float(dt), float(wb))
        slots = (self.cth, self.sth, self.iv, self.par, self.shift, self.active)
        return PlanCheck(*_check(xs, slots, float(gamma)))


class PlanCheck(NamedTuple):
    """A plan's nonlinear DT-CBF over the active slots: the smallest first-stage residual
    ``residual``, the smallest predicted ellipse barrier ``min_b`` and stopping barrier
    ``min_stop`` over the horizon (``inf`` where no such slot is active)."""

    residual: float
    min_b: float
    min_stop: float


@njit(cache=True)
def _check(plan, slots, gamma):
    """:class:`PlanCheck` of ``plan`` = (x0, us, dt, wb) against ``slots`` = (cth, sth, iv,
    par, shift, active) of a :class:`ProblemData`."""
    x0, us, dt, wb = plan
    cth, sth, iv, par, shift, active = slots
    val, _ = cbf_values(rollout(x0, us, dt, wb), cth, sth, iv, par)
    res, out = _cbf_residual(val, shift, active, gamma)
    first, min_b, min_stop = np.inf, np.inf, np.inf
    for j in range(res.shape[0]):
        if not active[j]:
            continue
        first = min(first, res[j, 0])
        for k in range(out.shape[1]):
            if par[j, 4] == STOP:
                min_stop = min(min_stop, out[j, k])
            else:
                min_b = min(min_b, out[j, k])
    return first, min_b, min_stop


@njit(cache=True)
def _cbf_residual(val, shift, active, gamma):
    """(residual (m, N), barrier (m, N + 1)) of :meth:`ProblemData.nonlinear_cbf`, ``inf`` in
    the unused slots."""
    m, n1 = val.shape
    res, out = np.full((m, n1 - 1), np.inf), np.full((m, n1), np.inf)
    for j in range(m):
        if not active[j]:
            continue
        for k in range(n1 - 1):
            res[j, k] = val[j, k + 1] - (1 - gamma) * val[j, k] - gamma * shift[j]
        out[j] = val[j]
    return res, out


class TickConstants(NamedTuple):
    """What :func:`freeze` reads of the configs, gathered once per controller and vehicle
    (:func:`tick_constants`): horizon ``n``, stage length ``dt`` [s], the vehicle's
    ``wheelbase`` [m] and acceleration bounds [m/s^2], ``lat_accel_max`` [m/s^2], ``steer_max``
    [rad], ``decel_ref`` [m/s^2], the error bounds ``eps`` (4,) (zero for the non-robust MPC),
    ``max_neighbours``, ``no_reverse``, the stopping slot's ``stop_par`` (5,) (empty: none), the
    ellipse ``mode``, ``recovery`` and the slot count ``m``."""

    n: int
    dt: float
    wheelbase: float
    a_min: float
    a_max: float
    lat_accel_max: float
    steer_max: float
    decel_ref: float
    eps: np.ndarray
    max_neighbours: int
    no_reverse: bool
    stop_par: np.ndarray
    mode: float
    recovery: bool
    m: int


def tick_constants(
    cfg: MpcConfig, bcfg: BarrierConfig, vehicle: VehicleConfig, m: int
) -> TickConstants:
    """The :class:`TickConstants` of ``m`` slots (:func:`slot_count`)."""
    if m != slot_count(bcfg):
        raise ValueError(f"prepare: {m} slots, the barrier config needs {slot_count(bcfg)}")
    stop_par = np.empty(0)
    if bcfg.stopping:
        d0 = vehicle.length + bcfg.stop_margin
        stop_par = np.array(
            [bcfg.stop_lag, min(bcfg.stop_decel, -vehicle.a_min), d0, -1.0, float(STOP)]
        )
    eps = bcfg.epsilon if cfg.robust else (0.0, 0.0, 0.0, 0.0)
    return TickConstants(
        cfg.horizon,
        float(cfg.dt),
        float(vehicle.wheelbase),
        float(vehicle.a_min),
        float(vehicle.a_max),
        float(cfg.lat_accel_max),
        float(vehicle.steer_max),
        float(cfg.decel_ref),
        np.asarray(eps, dtype=float),
        bcfg.max_neighbours,
        bool(bcfg.no_reverse),
        stop_par,
        float(bcfg.mode),
        bool(bcfg.recovery),
        m,
    )


def prepare(
    ego: np.ndarray,
    ref: Reference,
    sel: Selection,
    ubar: np.ndarray,
    road: Road,
    cfg: MpcConfig,
    bcfg: BarrierConfig,
    vehicle: VehicleConfig,
    m: int,
) -> ProblemData:
    """Freeze one tick's problem for one CAV (``ego`` (6,) exact state) with ``m`` slots
    (:func:`slot_count`): :func:`freeze` with the configs' :func:`tick_constants`."""
    return freeze(ego, ref, sel, ubar, road, tick_constants(cfg, bcfg, vehicle, m))


def freeze(
    ego: np.ndarray, ref: Reference, sel: Selection, ubar: np.ndarray, road: Road, tc: TickConstants
) -> ProblemData:
    """One tick's problem for one CAV (``ego`` (6,) exact state, ``ubar`` (N, 2) the nominal
    inputs before clipping) in one compiled call (:func:`_freeze`)."""
    lane = road.lanes[ref.lane]
    a_ref = tc.a_max if sel.hurry else float(ref.a_ref)
    plan = (ref.lane, float(ref.d0), float(ref.s0), float(ref.length), float(ref.v_ref), a_ref)
    geometry = (road.pts, road.cum, road.offsets, lane.points, lane.cum_s)
    cth, sth = float(np.cos(sel.theta)), float(np.sin(sel.theta))
    nbs = (sel.packed(tc.max_neighbours), sel.frame_params(), (cth, sth))
    x0, ub, xbar, phimax, refs, vref, aref, iv, par, active, b0, shift = _freeze(
        (np.asarray(ego, dtype=float), np.asarray(ubar, dtype=float)), plan, geometry, nbs, tc
    )
    u_cur = np.array([ego[4], ego[5]])
    vcap = float(ref.v_ref)
    slots = (iv, par, active, cth, sth, shift)
    return ProblemData(
        x0, u_cur, ub, xbar, refs, vref, aref, vcap, phimax, *slots, tc.a_min, tc.a_max, sel, b0
    )


@njit(cache=True)
def _freeze(state, plan, geometry, nbs, tc):
    """The arrays of :class:`ProblemData`: (x0, ubar, xbar, phimax, refs, vref, aref, iv, par,
    active, b0, shift) from ``state`` = (ego (6,), ubar (N, 2)), ``plan`` = (lane, d0, s0,
    length, v_ref, a_ref) of the reference, ``geometry`` = (road pts, cum, offsets, the lane's
    points, cum_s), ``nbs`` = (packed neighbour rows (k, ROW_WIDTH), the barrier frame
    (:meth:`Selection.frame_params`), (cos, sin) of its heading), and the
    :class:`TickConstants` ``tc``: the nominal plan and its references
    (:mod:`~safe_rmm.control.mpc_nominal`), then the neighbour intervals in their slots and the
    barrier now (:mod:`~safe_rmm.control.mpc_slots`)."""
    ego, ubar = state
    lane, d0, s0, length, v_ref, a_ref = plan
    pts, cum, offsets, lane_pts, lane_cum = geometry
    rows, frame, (cth, sth) = nbs
    n, dt = tc.n, tc.dt
    x0 = np.array([0.0, 0.0, ego[2], ego[3]])
    ub = ubar.copy()
    xbar, phimax = nominal(
        x0, ub, dt, tc.wheelbase, tc.a_min, tc.a_max, tc.lat_accel_max, tc.steer_max
    )
    refs = stage_refs(
        xbar, ego[0], ego[1], lane, d0, s0, length, pts, cum, offsets, lane_pts, lane_cum
    )
    vref, aref = speed_profile(ego[3], v_ref, n, dt, a_ref, tc.decel_ref)
    iv_nb = neighbour_intervals(rows, frame, np.arange(n + 1) * dt, tc.eps, tc.no_reverse)
    cases = rows[:, ROW_CASE].astype(np.int64)
    par_nb = rows[:, ROW_ELLIPSE : ROW_FIXED + 1]
    iv, par, active = fill_slots(
        iv_nb, par_nb, cases, tc.m, n + 1, tc.mode, tc.stop_par, dt, -tc.a_min
    )
    b0, _ = cbf_values(x0.reshape(1, 4), cth, sth, iv[:, :1], par)
    shift = np.minimum(b0[:, 0], 0.0) if tc.recovery else np.zeros(tc.m)
    return x0, ub, xbar, phimax, refs, vref, aref, iv, par, active, b0[:, 0], shift
