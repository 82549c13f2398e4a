"""The same QP as :mod:`~safe_rmm.control.mpc_qp`, condensed and solved by DAQP (dense, exact).

:func:`~safe_rmm.control.mpc_fill.fill` writes the sparse form (variables ``z = (X, w)``: states
X (4 (N + 1)), then ``w`` = inputs, CLF slacks and speed-cap slacks (5N), as laid out by
:mod:`~safe_rmm.control.mpc_layout`). Its first
4 (N + 1) rows (initial state, linearised dynamics) are equalities whose state block is unit
lower triangular (row r has a 1 on state r and otherwise only earlier states), so the states
are eliminated exactly: ``X = T w + t`` by forward substitution. The other rows become dense
rows in ``w`` (a row with no finite bound, an unused slot, is left out) and the cost
``0.5 z' P z + q' z`` becomes ``0.5 w' H w + f' w`` (H includes the states' part and the
1e-6 diagonal of every variable, so it is positive definite and factorised by DAQP as it is).
Slack variables stay variables, so the soft constraints (CLFs, speed cap) are soft exactly as
in the sparse form; the CBF and every other row stay hard.

DAQP is a dual active-set method: its result is the exact optimum of the condensed QP, or a
verdict (``exitflag`` -1: infeasible). Only ``exitflag == 1`` counts as solved. The solution
is expanded back to ``z`` so that the checks of :class:`~safe_rmm.control.mpc.RobustMpcCbf`
(row residuals, active CBF rows) read the very same rows as with OSQP.
"""

from __future__ import annotations

from typing import NamedTuple

import daqp
import numpy as np
from numba import njit

from safe_rmm.control.mpc_fill import INF, fill_problem
from safe_rmm.control.mpc_layout import N_INPUT, N_STATE, QpBuffers, qp_layout
from safe_rmm.control.mpc_model import MpcConfig, ProblemData
from safe_rmm.control.mpc_qp import count_active, largest_bound, max_violation

DAQP_STATUS = {
    1: "solved",
    2: "solved soft",
    -1: "primal infeasible",
    -2: "cycling",
    -3: "unbounded",
    -4: "maximum iterations reached",
    -5: "non convex",
    -6: "initial working set overdetermined",
}


class Condensed(NamedTuple):
    """The condensed QP in ``w`` (nw = nv - nx): ``h`` (nw, nw), ``f`` (nw,), the simple bounds
    ``xl``/``xu`` (nw,) of ``w``, and the other kept rows ``ac`` (rows - nx, nw) with bounds
    ``bl``/``bu``."""

    h: np.ndarray
    f: np.ndarray
    xl: np.ndarray
    xu: np.ndarray
    ac: np.ndarray
    bl: np.ndarray
    bu: np.ndarray


@njit(cache=True)
def condense(buf, nx, out):
    """Eliminate the states (the first ``nx`` rows and columns) of the sparse-form QP.

    ``buf`` is the :class:`~safe_rmm.control.mpc_layout.QpBuffers` as written by :func:`fill`.
    Writes :class:`Condensed` ``out`` (the simple bounds from the rows with a single unit entry
    on one ``w``); returns (T (nx, nw), t (nx,), the number of kept rows).
    """
    d_a, d_p, q, lo, hi = buf.d_a, buf.d_p, buf.q, buf.lo, buf.hi
    h, f, xl, xu, ac, bl, bu = out.h, out.f, out.xl, out.xu, out.ac, out.bl, out.bu
    nv = d_a.shape[1]
    nw, nr = nv - nx, d_a.shape[0]
    tm = np.zeros((nx, nw))
    t0 = np.zeros(nx)
    for r in range(nx):  # unit lower-triangular forward substitution: X_r = T_r w + t_r
        t0[r] = lo[r]
        for c in range(nw):
            tm[r, c] = -d_a[r, nx + c]
        for c in range(r):
            e = d_a[r, c]
            if e != 0.0:
                t0[r] -= e * t0[c]
                for cc in range(nw):
                    tm[r, cc] -= e * tm[c, cc]
    pf = d_p + d_p.T
    for i in range(nv):
        pf[i, i] = d_p[i, i]
    pxx = np.ascontiguousarray(pf[:nx, :nx])
    pxw = np.ascontiguousarray(pf[:nx, nx:])
    pt = pxx @ tm + pxw
    tt = np.ascontiguousarray(tm.T)
    h[:, :] = tt @ pt + pxw.T @ tm + pf[nx:, nx:]
    f[:] = tt @ (pxx @ t0 + q[:nx]) + pxw.T @ t0 + q[nx:]
    xl[:] = -INF
    xu[:] = INF
    kept = 0
    for r in range(nx, nr):
        if lo[r] <= -INF / 2 and hi[r] >= INF / 2:
            continue
        n_x, n_w, col = 0, 0, -1
        for c in range(nx):
            n_x += d_a[r, c] != 0.0
        for c in range(nw):
            if d_a[r, nx + c] != 0.0:
                n_w, col = n_w + 1, c
        if n_x == 0 and n_w == 1 and d_a[r, nx + col] == 1.0:  # a simple bound on w[col]
            xl[col], xu[col] = max(xl[col], lo[r]), min(xu[col], hi[r])
            continue
        off = 0.0
        for c in range(nw):
            ac[kept, c] = d_a[r, nx + c]
        for s in range(nx):  # each row has a few state entries
            e = d_a[r, s]
            if e != 0.0:
                off += e * t0[s]
                for c in range(nw):
                    ac[kept, c] += e * tm[s, c]
        bl[kept] = lo[r] - off if lo[r] > -INF / 2 else -INF
        bu[kept] = hi[r] - off if hi[r] < INF / 2 else INF
        kept += 1
    return tm, t0, kept


@njit(cache=True)
def expand(tm, t0, w, d_a, z, az):
    """``z = (T w + t, w)`` and ``az = A z`` (dense sparse-form rows)."""
    nx = t0.shape[0]
    z[:nx] = tm @ w + t0
    z[nx:] = w
    az[:] = d_a @ z


class DenseQpSolver:
    """The condensed QP of horizon ``n`` and ``m`` slots, solved by DAQP (same interface as
    :class:`~safe_rmm.control.mpc_qp.QpSolver`: ``warm``, ``load``, ``residual_tol``,
    ``solve``, ``solution``, ``split``, ``active_cbf``)."""

    def __init__(self, n: int, m: int, cfg: MpcConfig) -> None:
        self.n, self.m, self.cfg = n, m, cfg
        self.layout = qp_layout(n, m)
        self.nv, self.nr = self.layout.nv, self.layout.nr
        self.nx = self.layout.u  # the states come first
        nw = self.nv - self.nx
        self.d_a, self.d_p = np.zeros((self.nr, self.nv)), np.zeros((self.nv, self.nv))
        self.q, self.lo, self.hi = np.zeros(self.nv), np.zeros(self.nr), np.zeros(self.nr)
        self.buffers = QpBuffers(self.d_a, self.d_p, self.q, self.lo, self.hi)
        self.h, self.f = np.zeros((nw, nw)), np.zeros(nw)
        self.xl, self.xu = np.zeros(nw), np.zeros(nw)
        self.ac = np.zeros((self.nr - self.nx, nw))
        self.bl, self.bu = np.zeros(self.nr - self.nx), np.zeros(self.nr - self.nx)
        self.condensed = Condensed(self.h, self.f, self.xl, self.xu, self.ac, self.bl, self.bu)
        self.z, self.az = np.zeros(self.nv), np.zeros(self.nr)
        self.cbf_first = self.layout.cbf
        self._cond = None

    def warm(self, pd: ProblemData) -> None:
        """Nothing to warm: DAQP solves each condensed QP from scratch (exactly)."""

    def load(self, pd: ProblemData, cst: np.ndarray, w: np.ndarray) -> None:
        """Linearise around ``pd.xbar``/``pd.ubar`` (:func:`fill`) and condense."""
        fill_problem(self, pd, cst, w)
        self._cond = condense(self.buffers, self.nx, self.condensed)

    def residual_tol(self) -> float:
        """The same acceptance bound on row violations as :class:`QpSolver` (OSQP's eps)."""
        return 10.0 * self.cfg.osqp_eps * (1.0 + largest_bound(self.lo))

    def solve(self):
        """Solve; returns (status string, solved cleanly, z, largest row violation)."""
        tm, t0, kept = self._cond
        nw = len(self.f)
        w, _, flag, _ = daqp.solve(
            self.h,
            self.f,
            np.ascontiguousarray(self.ac[:kept]),
            np.concatenate((self.xu, self.bu[:kept])),
            np.concatenate((self.xl, self.bl[:kept])),
            np.zeros(nw + kept, dtype=np.int32),
            eps_prox=0.0,
            iter_limit=self.cfg.daqp_iter_limit,
        )
        status = DAQP_STATUS.get(int(flag), f"daqp exitflag {int(flag)}")
        if flag != 1:
            return status, False, self.z, 0.0
        expand(tm, t0, np.asarray(w, dtype=float), self.d_a, self.z, self.az)
        return status, True, self.z, max_violation(self.az, self.lo, self.hi)

    def solution(self) -> np.ndarray:
        """The last solution vector ``z`` (nv,) in the sparse form's variables."""
        return self.z

    def split(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(states (N + 1, 4), inputs (N, 2)) of a solution vector."""
        lay = self.layout
        return z[: lay.u].reshape(-1, N_STATE), z[lay.u : lay.ev].reshape(-1, N_INPUT)

    def active_cbf(self, z: np.ndarray, tol: float = 1e-4) -> int:
        """Number of CBF rows at their bound (``z`` the last solution)."""
        return count_active(self.az, self.lo, self.cbf_first, tol)
