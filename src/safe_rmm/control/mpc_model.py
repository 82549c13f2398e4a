"""What both MPC-CBF controllers share: config, discretised bicycle, the per-tick problem data.

The prediction model is :func:`safe_rmm.sim.dynamics.bicycle_xdot` with the input held over a
stage of ``dt``, integrated like the truth model (constant acceleration, midpoint heading):
``D = v dt + a dt^2 / 2``, ``psi+ = psi + D phi / L``, ``p+ = p + D (cos, sin)(psi + D phi/(2L))``,
``v+ = v + a dt``. Positions are relative to the ego's position at the tick.

:func:`prepare` freezes everything that does not depend on the decision for this tick: the
neighbour intervals (robust CV predictions), the reference points on the lane along the nominal
trajectory (previous plan, shifted), the reference speed profile, the pursuit headings and the
speed-dependent steering bound. The QP (SQP iterations) and the NLP then solve the same problem.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numba import njit
from pydantic import Field

from safe_rmm.config import Frozen
from safe_rmm.control.barrier import (
    LANE_FRONT,
    PRECEDING,
    STOP,
    BarrierConfig,
    stop_barrier,
    worst_barrier,
)
from safe_rmm.control.base import Reference
from safe_rmm.control.mpc_layout import QpData
from safe_rmm.control.neighbours import Selection
from safe_rmm.sim.dynamics import VehicleConfig
from safe_rmm.sim.road import Road, lane_point, project_points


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
        "osqp",
        description="QP solver of robust_mpc: osqp (the sparse QP, the reference) or "
        "daqp (the same QP condensed to the inputs and slacks, dense active set, exact)",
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


@njit(cache=True)
def step(x, u, dt, wb):
    """One stage of the discretised bicycle; ``x`` (4,), ``u`` (2,) -> (4,)."""
    v, a, phi = x[3], u[0], u[1]
    dist = v * dt + 0.5 * a * dt * dt
    m = x[2] + 0.5 * dist * phi / wb
    return np.array(
        [x[0] + dist * np.cos(m), x[1] + dist * np.sin(m), x[2] + dist * phi / wb, v + a * dt]
    )


@njit(cache=True)
def step_jac(x, u, dt, wb):
    """Jacobians (A (4, 4), B (4, 2)) of :func:`step`."""
    v, a, phi = x[3], u[0], u[1]
    dist = v * dt + 0.5 * a * dt * dt
    m = x[2] + 0.5 * dist * phi / wb
    c, s = np.cos(m), np.sin(m)
    A, B = np.eye(4), np.zeros((4, 2))
    dm_dd = 0.5 * phi / wb  # dm / d dist
    for row in range(2):
        f, df = (c, -s) if row == 0 else (s, c)
        A[row, 2] = dist * df
        A[row, 3] = dt * (f + dist * df * dm_dd)
        B[row, 0] = 0.5 * dt * dt * (f + dist * df * dm_dd)
        B[row, 1] = dist * df * 0.5 * dist / wb
    A[2, 3] = dt * phi / wb
    B[2, 0] = 0.5 * dt * dt * phi / wb
    B[2, 1] = dist / wb
    B[3, 0] = dt
    return A, B


@njit(cache=True)
def rollout(x0, us, dt, wb):
    """States (N + 1, 4) from ``x0`` under inputs ``us`` (N, 2)."""
    xs = np.empty((us.shape[0] + 1, 4))
    xs[0] = x0
    for k in range(us.shape[0]):
        xs[k + 1] = step(xs[k], us[k], dt, wb)
    return xs


@njit(cache=True)
def cbf_values(xs, cth, sth, iv, par):
    """Worst-case barrier (m, N + 1) and its gradient (m, N + 1, 4) along states ``xs``.

    ``iv`` (m, N + 1, 4) frame intervals, ``par`` (m, 5) = (a, b, v0, fixed_scale, mode); a
    ``STOP`` slot (the stopping-distance barrier) reads its wall from ``iv[j, k, 0]`` and
    ``par[j, :3]`` = (tau, beta, scale).
    """
    m, n1 = iv.shape[0], xs.shape[0]
    val, grad = np.zeros((m, n1)), np.zeros((m, n1, 4))
    for j in range(m):
        for k in range(n1):
            rl = cth * xs[k, 0] + sth * xs[k, 1]
            rt = -sth * xs[k, 0] + cth * xs[k, 1]
            if int(par[j, 4]) == STOP:
                b, gl, gv = stop_barrier(rl, xs[k, 3], iv[j, k, 0], par[j, 0], par[j, 1], par[j, 2])
                val[j, k] = b
                grad[j, k, 0], grad[j, k, 1], grad[j, k, 3] = cth * gl, sth * gl, gv
                continue
            b, gl, gt, gv = worst_barrier(
                rl,
                rt,
                xs[k, 3],
                iv[j, k, 0],
                iv[j, k, 1],
                iv[j, k, 2],
                iv[j, k, 3],
                par[j, 0],
                par[j, 1],
                par[j, 2],
                par[j, 3],
                int(par[j, 4]),
            )
            val[j, k] = b
            grad[j, k, 0] = cth * gl - sth * gt
            grad[j, k, 1] = sth * gl + cth * gt
            grad[j, k, 3] = gv
    return val, grad


@njit(cache=True)
def _smooth_d(s, d0, s0, length):
    u = min(max((s - s0) / length, 0.0), 1.0)
    return d0 * (1.0 - u * u * (3.0 - 2.0 * u))


@njit(cache=True)
def stage_refs(xs, ox, oy, lane, d0, s0, length, pts, cum, offsets, lane_pts, lane_cum):
    """Reference along nominal states ``xs`` (N + 1, 4) (relative to (ox, oy)).

    Returns (N + 1, 6): centre point (cx, cy) relative to the origin, unit normal (nx, ny),
    d_ref at the projection, pursuit heading toward (s + look, d_ref(s + look)).
    """
    n1 = xs.shape[0]
    xy = np.empty((n1, 2))
    xy[:, 0], xy[:, 1] = xs[:, 0] + ox, xs[:, 1] + oy
    sp, _, _ = project_points(xy, lane_pts, lane_cum)
    out = np.empty((n1, 6))
    for k in range(n1):
        cx, cy, h = lane_point(lane, sp[k], 0.0, pts, cum, offsets)
        out[k, 0], out[k, 1] = cx - ox, cy - oy
        out[k, 2], out[k, 3] = -np.sin(h), np.cos(h)
        out[k, 4] = _smooth_d(sp[k], d0, s0, length)
        look = max(6.0, 0.9 * xs[k, 3])
        sl = sp[k] + look
        tx, ty, _ = lane_point(lane, sl, _smooth_d(sl, d0, s0, length), pts, cum, offsets)
        hd = np.arctan2(ty - xy[k, 1], tx - xy[k, 0])
        out[k, 5] = xs[k, 2] + np.arctan2(np.sin(hd - xs[k, 2]), np.cos(hd - xs[k, 2]))
    return out


@dataclass
class ProblemData:
    """Everything one tick's MPC problem needs (shapes with N stages and m neighbour slots).

    The last slot is the stopping-distance barrier when ``BarrierConfig.stopping`` is on.
    x0 (4,) relative initial state; u_cur (2,) actual (a, phi); ubar (N, 2) nominal inputs;
    xbar (N + 1, 4) nominal states; refs (N + 1, 6) from :func:`stage_refs`; vref (N + 1,)
    reference speeds, aref (N,) reference accelerations, vcap [m/s]; phimax (N,) steering bound;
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

    def nonlinear_cbf(self, us: np.ndarray, dt: float, wb: float, gamma: float):
        """(DT-CBF residual (m, N), barrier (m, N + 1)) of the true model under inputs ``us``."""
        xs = rollout(self.x0, us, dt, wb)
        val, _ = cbf_values(xs, self.cth, self.sth, self.iv, self.par)
        return _cbf_residual(val, self.shift, self.active, float(gamma))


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


def speed_profile(
    v0: float, ref: Reference, n: int, dt: float, a_ref: float, decel: float
) -> tuple[np.ndarray, np.ndarray]:
    """Reference speeds (n + 1,) from ``v0`` at ``a_ref`` toward ``v_ref``, and their rates (n,)."""
    return _speed_profile(float(v0), float(ref.v_ref), n, dt, float(a_ref), decel)


@njit(cache=True)
def _speed_profile(v0, v_ref, n, dt, a_ref, decel):
    v = np.empty(n + 1)
    v[0] = v0
    for k in range(n):
        up = min(v_ref, v[k] + a_ref * dt) if v[k] <= v_ref else v[k]
        v[k + 1] = max(up, v[k] - decel * dt) if v[k] > v_ref else up
    return v, np.diff(v) / dt


@njit(cache=True)
def _nominal(x0, ubar, dt, wb, a_min, a_max, lat_accel_max, steer_max):
    """Nominal inputs clipped to [a_min, a_max] (and never reversing), their states, and the
    speed-dependent steering bound; ``ubar`` (N, 2) is modified in place."""
    n = ubar.shape[0]
    for k in range(n):
        ubar[k, 0] = min(max(ubar[k, 0], a_min), a_max)
    xbar = rollout(x0, ubar, dt, wb)
    if xbar[:, 3].min() < 0:  # keep the nominal physical: stop instead of reversing
        for k in range(n):
            ubar[k, 0] = max(ubar[k, 0], -xbar[k, 3] / dt)
            xbar[k + 1] = step(xbar[k], ubar[k], dt, wb)
    phimax = np.empty(n)
    for k in range(n):
        phimax[k] = min(steer_max, lat_accel_max * wb / max(xbar[k, 3], 1.0) ** 2)
    return xbar, phimax


@njit(cache=True)
def _slots(iv_nb, par_nb, cases, m, n1, mode, stop_par, dt, decel):
    """Intervals (m, n1, 4), ellipse parameters (m, 5) and the in-use flags (m,) of the slots.

    The first ``len(iv_nb)`` slots hold the neighbours (``iv_nb`` their intervals, ``par_nb``
    (k, 4) their (a, b, v0, fixed_scale), ``cases`` (k,)); unused slots a far-away box. With
    ``stop_par`` (5,) = (tau, beta, d0, -1, STOP) (empty: no stopping barrier) the last slot
    holds the stopping barrier when there is a wall (:func:`stop_wall`).
    """
    iv = np.empty((m, n1, 4))
    par = np.empty((m, 5))
    active = np.zeros(m, dtype=np.bool_)
    for j in range(m):
        for k in range(n1):
            iv[j, k, 0], iv[j, k, 1] = 1e3 - 1.0, 1e3
            iv[j, k, 2], iv[j, k, 3] = 1e3 - 1.0, 1e3
        par[j, 0], par[j, 1], par[j, 2], par[j, 3], par[j, 4] = 1.0, 1.0, 1.0, -1.0, mode
    k_nb = iv_nb.shape[0]
    if k_nb == 0:
        return iv, par, active
    iv[:k_nb] = iv_nb
    for j in range(k_nb):
        par[j, :4] = par_nb[j]
        active[j] = True
    if stop_par.shape[0]:
        wall = _stop_wall(iv_nb, cases, dt, decel, stop_par[2])
        if np.isfinite(wall):
            iv[m - 1, :, 0] = wall
            par[m - 1] = stop_par
            active[m - 1] = True
    return iv, par, active


def slot_count(bcfg: BarrierConfig) -> int:
    """Constraint slots of one CAV's problem: the neighbours, plus one stopping barrier."""
    return bcfg.max_neighbours + int(bcfg.stopping)


def stop_wall(sel: Selection, iv: np.ndarray, dt: float, decel: float, d0: float) -> float:
    """The stopping barrier's wall ``W`` [m] in the frame (:mod:`~safe_rmm.control.barrier`).

    The nearest worst-case stopping point of the vehicles ahead on the ego's way (case i,
    the front of case ii, virtual stops), minus ``d0``; ``inf`` when there is none. ``iv`` are
    their frame intervals at stage times ``k dt``, so the lowest frame speed is
    ``(iv[j, 1, 0] - iv[j, 0, 0]) / dt``; ``decel`` is the other vehicles' hardest braking.
    """
    cases = np.array([nb.case for nb in sel.neighbours[: len(iv)]], dtype=np.int64)
    return _stop_wall(np.asarray(iv, dtype=float), cases, float(dt), float(decel), float(d0))


@njit(cache=True)
def _stop_wall(iv, cases, dt, decel, d0):
    wall = np.inf
    for j in range(min(iv.shape[0], cases.shape[0])):
        if cases[j] == PRECEDING or cases[j] == LANE_FRONT:
            u = (iv[j, 1, 0] - iv[j, 0, 0]) / dt
            u = 0.0 if 0.0 > u else u  # max(u, 0.0)
            x = iv[j, 0, 0] + u * u / (2.0 * decel) - d0
            wall = x if x < wall else wall  # min(wall, x)
    return wall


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
    (:func:`slot_count`)."""
    n, wb = cfg.horizon, vehicle.wheelbase
    x0 = np.array([0.0, 0.0, ego[2], ego[3]])
    ubar = ubar.copy()
    xbar, phimax = _nominal(
        x0, ubar, cfg.dt, wb, vehicle.a_min, vehicle.a_max, cfg.lat_accel_max, vehicle.steer_max
    )
    lane = road.lanes[ref.lane]
    refs = stage_refs(
        xbar,
        ego[0],
        ego[1],
        ref.lane,
        ref.d0,
        ref.s0,
        ref.length,
        road.pts,
        road.cum,
        road.offsets,
        lane.points,
        lane.cum_s,
    )
    a_ref = vehicle.a_max if sel.hurry else ref.a_ref
    vref, aref = speed_profile(ego[3], ref, n, cfg.dt, a_ref, cfg.decel_ref)
    eps = bcfg.epsilon if cfg.robust else (0.0, 0.0, 0.0, 0.0)
    if m != slot_count(bcfg):
        raise ValueError(f"prepare: {m} slots, the barrier config needs {slot_count(bcfg)}")
    nb = sel.neighbours[: bcfg.max_neighbours]
    k = len(nb)
    iv_nb = sel.intervals(np.arange(n + 1) * cfg.dt, eps, bcfg.no_reverse)[:k]
    par_nb = np.empty((k, 4))
    cases = np.empty(k, dtype=np.int64)
    for j, nbj in enumerate(nb):
        p = nbj.params
        par_nb[j, 0], par_nb[j, 1], par_nb[j, 2], par_nb[j, 3] = p.a, p.b, p.v0, nbj.fixed_speed
        cases[j] = nbj.case
    stop_par = np.empty(0)
    if bcfg.stopping:
        d0 = vehicle.length + bcfg.stop_margin
        stop_par = np.array(
            [bcfg.stop_lag, min(bcfg.stop_decel, -vehicle.a_min), d0, -1.0, float(STOP)]
        )
    iv, par, active = _slots(
        iv_nb, par_nb, cases, m, n + 1, float(bcfg.mode), stop_par, cfg.dt, -vehicle.a_min
    )
    cth, sth = float(np.cos(sel.theta)), float(np.sin(sel.theta))
    b0, _ = cbf_values(x0[None, :], cth, sth, iv[:, :1], par)
    shift = np.minimum(b0[:, 0], 0.0) if bcfg.recovery else np.zeros(m)
    return ProblemData(
        x0,
        np.array([ego[4], ego[5]]),
        ubar,
        xbar,
        refs,
        vref,
        aref,
        float(ref.v_ref),
        phimax,
        iv,
        par,
        active,
        cth,
        sth,
        shift,
        vehicle.a_min,
        vehicle.a_max,
        sel,
        b0[:, 0],
    )


def shift_inputs(us: np.ndarray, frac: float) -> np.ndarray:
    """Previous plan (N, 2) advanced by ``frac`` of a stage (linear interpolation)."""
    return _shift_inputs(np.asarray(us, dtype=float), float(frac))


@njit(cache=True)
def _shift_inputs(us, frac):
    n, out = us.shape[0], np.empty(us.shape)
    for k in range(n):
        nxt = us[min(k + 1, n - 1)]
        for j in range(us.shape[1]):
            out[k, j] = (1.0 - frac) * us[k, j] + frac * nxt[j]
    return out
