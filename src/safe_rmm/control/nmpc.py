"""The same MPC-CBF-CLF problem as :mod:`~safe_rmm.control.mpc`, as an NLP for CasADi + IPOPT.

The cross-check and benchmark peer: identical selection, frozen per-tick data
(:func:`~safe_rmm.control.mpc_model.prepare`), cost, bounds, CLFs and hard DT-CBF rows, but the
dynamics, CLFs and worst-case barrier (``fmax`` nearest-point form) are kept nonlinear. One
``nlpsol`` is built per (horizon, slots) and re-solved with new parameters each tick, warm-started
from the nominal (previous) plan. Only IPOPT's ``Solve_Succeeded`` counts; anything else falls
back exactly like the QP controller.

Construct as ``NonlinearMpcCbf(vehicle, MpcConfig(...), BarrierConfig(...))``.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from safe_rmm.control.barrier_config import STOP, VERTEX
from safe_rmm.control.mpc_base import MpcCbfBase
from safe_rmm.control.mpc_fill import heading_bound, lane_heading, wrap
from safe_rmm.control.mpc_layout import QpWeights, qp_layout
from safe_rmm.control.mpc_model import ProblemData


def _step(x, u, dt, wb):
    dist = x[3] * dt + 0.5 * u[0] * dt * dt
    m = x[2] + 0.5 * dist * u[1] / wb
    return ca.vertcat(
        x[0] + dist * ca.cos(m), x[1] + dist * ca.sin(m), x[2] + dist * u[1] / wb, x[3] + u[0] * dt
    )


def _worst(x, cth, sth, iv, par, mode):
    """Worst-case barrier (symbolic) of ego state ``x`` for interval ``iv`` (4,), ``par`` (5,)."""
    rl = cth * x[0] + sth * x[1]
    rt = -sth * x[0] + cth * x[1]
    if mode == STOP:  # the stopping-distance barrier: wall iv[0], par = (tau, beta, scale)
        v = ca.fmax(x[3], 0)
        return (iv[0] - rl - par[0] * v - v * v / (2 * par[1])) / par[2]
    s = ca.if_else(par[3] >= 0, par[3], ca.fmax(x[3], 0)) + par[2]
    ia, ib = 1 / (par[0] * s) ** 2, 1 / (par[1] * s) ** 2
    if mode == VERTEX:
        dl = ca.fmax(ca.fmax(iv[0] - rl, rl - iv[1]), 0)
        dt = ca.fmax(ca.fmax(iv[2] - rt, rt - iv[3]), 0)
        return dl * dl * ia + dt * dt * ib - 1
    cl, ct = rl - 0.5 * (iv[0] + iv[1]), rt - 0.5 * (iv[2] + iv[3])
    hl, ht = 0.5 * (iv[1] - iv[0]), 0.5 * (iv[3] - iv[2])
    return (
        (cl * cl - 2 * (ca.fabs(cl) + hl) * hl) * ia
        + (ct * ct - 2 * (ca.fabs(ct) + ht) * ht) * ib
        - 1
    )


class _Nlp:
    """Symbolic problem and solver for horizon ``n``, ``m`` slots."""

    def __init__(self, n, m, cfg, bcfg, vehicle):
        self.n, self.m = n, m
        dt, wb, gam = cfg.dt, vehicle.wheelbase, bcfg.gamma
        w, lay = QpWeights.of(cfg, vehicle), qp_layout(n, m)
        z = ca.SX.sym("z", lay.nv)
        X = ca.reshape(z[: lay.u], 4, n + 1)
        U = ca.reshape(z[lay.u : lay.ev], 2, n)
        ev, ep, sg = z[lay.ev : lay.ep], z[lay.ep : lay.sg], z[lay.sg :]
        self.np_ = 2 + 6 * (n + 1) + (n + 1) + n + 1 + m * (4 * (n + 1) + 5 + 2) + 2
        p = ca.SX.sym("p", self.np_)
        ucur, refs = p[0:2], ca.reshape(p[2 : 2 + 6 * (n + 1)], n + 1, 6)
        o = 2 + 6 * (n + 1)
        vref, aref, vcap = p[o : o + n + 1], p[o + n + 1 : o + 2 * n + 1], p[o + 2 * n + 1]
        o += 2 * n + 2
        f, g = 0, []
        for k in range(n):
            g.append(X[:, k + 1] - _step(X[:, k], U[:, k], dt, wb))
        for k in range(n):
            a, phi = U[0, k], U[1, k]
            f += w.accel * (a - aref[k]) ** 2 + w.steer * phi**2
            pa, pp = (ucur[0], ucur[1]) if k == 0 else (U[0, k - 1], U[1, k - 1])
            f += w.daccel * (a - pa) ** 2 + w.dsteer * (phi - pp) ** 2
            f += w.clf_v * ev[k] ** 2 + w.clf_psi * ep[k] ** 2
            f += w.vcap * sg[k] ** 2 + w.vcap_lin * sg[k]
            g.append(phi - pp)
            g.append(X[3, k + 1] - sg[k] - vcap)
            e_v = X[3, k] - vref[k]
            g.append(2 * e_v * (a - aref[k]) + w.rate_v * e_v**2 - ev[k])
            e_p = X[2, k] - refs[k, 5]
            g.append(2 * e_p * X[3, k] * phi / wb + w.rate_psi * e_p**2 - ep[k])
        for k in range(1, n + 1):
            lat = refs[k, 2] * (X[0, k] - refs[k, 0]) + refs[k, 3] * (X[1, k] - refs[k, 1])
            f += w.lat * (w.terminal if k == n else 1.0) * (lat - refs[k, 4]) ** 2
        cth, sth = p[-2], p[-1]
        for j in range(m):
            mode = STOP if (bcfg.stopping and j == m - 1) else bcfg.mode
            iv = ca.reshape(p[o : o + 4 * (n + 1)], n + 1, 4)
            e = o + 4 * (n + 1)
            par, act, shift = p[e : e + 5], p[e + 5], p[e + 6]
            o = e + 7
            bs = [_worst(X[:, k], cth, sth, iv[k, :], par, mode) for k in range(n + 1)]
            for k in range(n):
                g.append(act * (bs[k + 1] - (1 - gam) * bs[k] - gam * shift))
        self.n_cbf = m * n
        opts = {
            "ipopt.print_level": 0,
            "print_time": False,
            "ipopt.sb": "yes",
            "ipopt.max_iter": cfg.ipopt_max_iter,
            "ipopt.tol": 1e-6,
            "ipopt.acceptable_iter": 0,
        }
        self.solver = ca.nlpsol(
            "nmpc", "ipopt", {"x": z, "p": p, "f": f, "g": ca.vertcat(*g)}, opts
        )

    def params(self, pd: ProblemData) -> np.ndarray:
        parts = [pd.u_cur, pd.refs.T.ravel(), pd.vref, pd.aref, [pd.vcap]]
        for j in range(self.m):
            parts += [pd.iv[j].T.ravel(), pd.par[j], [float(pd.active[j])], [pd.shift[j]]]
        parts.append([pd.cth, pd.sth])
        return np.concatenate([np.asarray(x, dtype=float).ravel() for x in parts])

    def bounds(self, pd: ProblemData, cfg, vehicle, alpha: float = -1.0):
        lay, inf = qp_layout(self.n, self.m), np.inf
        n, nx, nu = self.n, lay.u, lay.ev
        lbx, ubx = np.full(lay.nv, -inf), np.full(lay.nv, inf)
        lbx[:4] = ubx[:4] = pd.x0
        lbx[7:nx:4] = 0.0  # v_k >= 0, k >= 1
        lbx[nx:nu:2], ubx[nx:nu:2] = pd.a_min, pd.a_max
        lbx[nx + 1 : nu : 2], ubx[nx + 1 : nu : 2] = -pd.phimax, pd.phimax
        lbx[lay.sg :] = 0.0
        if alpha >= 0.0:  # |psi_k - h_k| bound, as the QP's rows
            e0 = abs(wrap(pd.x0[2] - lane_heading(pd.refs, 0)))
            for k in range(1, n + 1):
                lbx[4 * k + 2], ubx[4 * k + 2] = heading_bound(pd.refs, pd.xbar[k, 2], k, alpha, e0)
        rd = vehicle.steer_rate_max * cfg.dt
        lbg, ubg = [np.zeros(4 * n)], [np.zeros(4 * n)]
        per = np.zeros((n, 4)), np.zeros((n, 4))
        per[0][:, 0], per[1][:, 0] = -rd, rd
        per[0][0, 0] = min(-rd, pd.phimax[0] - pd.u_cur[1])
        per[1][0, 0] = max(rd, -pd.phimax[0] - pd.u_cur[1])
        per[0][:, 1:], per[1][:, 1] = -inf, 0.0
        per[1][:, 2:] = 0.0
        lbg += [per[0].ravel()]
        ubg += [per[1].ravel()]
        lbg.append(np.zeros(self.n_cbf))
        ubg.append(np.full(self.n_cbf, inf))
        return lbx, ubx, np.concatenate(lbg), np.concatenate(ubg)


class NonlinearMpcCbf(MpcCbfBase):
    """CasADi + IPOPT reference implementation of the robust MPC-CBF-CLF."""

    name = "nonlinear_mpc"

    def __init__(self, vehicle=None, cfg=None, barrier=None) -> None:
        super().__init__(vehicle, cfg, barrier)
        self.nlp = _Nlp(self.cfg.horizon, self.slots(), self.cfg, self.barrier, self.vehicle)
        self.last_z: list[np.ndarray | None] = []

    def solve(self, k: int, pd: ProblemData):
        if self.covered(pd):
            return "barrier_violated", None, {}
        n, nx = self.cfg.horizon, 4 * (self.cfg.horizon + 1)
        z0 = np.zeros(9 * n + 4)
        z0[:nx], z0[nx : nx + 2 * n] = pd.xbar.ravel(), pd.ubar.ravel()
        lbx, ubx, lbg, ubg = self.nlp.bounds(pd, self.cfg, self.vehicle, self.heading_limit())
        sol = self.nlp.solver(
            x0=np.clip(z0, lbx, ubx), p=self.nlp.params(pd), lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg
        )
        status = self.nlp.solver.stats()["return_status"]
        if status != "Solve_Succeeded":
            return status, None, {}
        z = np.asarray(sol["x"]).ravel()
        gv = np.asarray(sol["g"]).ravel()[-self.nlp.n_cbf :]
        act = np.repeat(pd.active, n)
        return (
            "solved",
            z[nx : nx + 2 * n].reshape(n, 2),
            {"active": int(np.sum(act & (gv < 1e-5)))},
        )
