"""The OSQP workspace of the MPC-CBF's sparse QP, with a fixed sparsity pattern built once per size.

:class:`QpSolver` loads the QP that :func:`~safe_rmm.control.mpc_fill.fill` writes for one SQP
iteration, gathered into the CSC data arrays of :func:`~safe_rmm.control.mpc_layout.pattern`, and
drives the OSQP workspace through its compiled solver object (osqp >= 1.0), which skips the
Python wrapper's per-call copies and clipping. The kernels beside it check a solution: the
product ``A z``, the largest row violation and the CBF rows at their bound.
"""

from __future__ import annotations

from functools import cache

import numpy as np
import osqp
from numba import njit
from scipy import sparse

from safe_rmm.control.mpc_fill import INF, fill_problem
from safe_rmm.control.mpc_layout import (
    N_INPUT,
    N_STATE,
    QpBuffers,
    QpWeights,
    pattern,
    qp_layout,
    sizes,
)
from safe_rmm.control.mpc_model import MpcConfig, ProblemData
from safe_rmm.errors import SolveInterrupted


def _csc(entries: list, shape: tuple[int, int], fill: float):
    """CSC matrix of placeholders; returns (matrix, rows, cols) in CSC data order."""
    rows, cols = np.array(entries, dtype=np.int64).T
    order = np.lexsort((rows, cols))
    rows, cols = rows[order], cols[order]
    vals = np.where(rows == cols, 1.0, fill)
    indptr = np.searchsorted(cols, np.arange(shape[1] + 1)).astype(np.int64)
    return sparse.csc_matrix((vals, rows, indptr), shape=shape), rows, cols


@njit(cache=True)
def gather(dense, rows, cols, out):
    for t in range(rows.shape[0]):
        out[t] = dense[rows[t], cols[t]]


@njit(cache=True)
def a_times(ax, rows, cols, z, out):
    """``out = A z`` for A given by its CSC data ``ax`` at (``rows``, ``cols``)."""
    out[:] = 0.0
    for t in range(rows.shape[0]):
        out[rows[t]] += ax[t] * z[cols[t]]


@njit(cache=True)
def max_violation(az, lo, hi):
    """Largest violation of ``lo <= az <= hi`` (<= 0 when all rows hold)."""
    worst = -INF
    for r in range(az.shape[0]):
        worst = max(worst, lo[r] - az[r], az[r] - hi[r])
    return worst


@njit(cache=True)
def largest_bound(lo):
    """max |lo_r| over the finite lower bounds (the scale of the residual tolerance)."""
    out = 0.0
    for r in range(lo.shape[0]):
        if abs(lo[r]) < INF / 10:
            out = max(out, abs(lo[r]))
    return out


@njit(cache=True)
def count_active(az, lo, first, tol):
    """Rows ``first..`` with a finite lower bound that ``az`` meets within ``tol``."""
    out = 0
    for r in range(first, az.shape[0]):
        if lo[r] > -INF / 2 and az[r] - lo[r] < tol * (1.0 + abs(lo[r])):
            out += 1
    return out


@cache
def _templates(n: int, m: int):
    """CSC placeholders of A and P and their (rows, cols) data orders, built once per size."""
    nv, nr = sizes(n, m)
    a_ent, p_ent = pattern(n, m)
    return _csc(a_ent, (nr, nv), 1.0), _csc(p_ent, (nv, nv), 1e-3)


class QpSolver:
    """One OSQP problem for horizon ``n`` and ``m`` slots, built once, then only updated."""

    def __init__(self, n: int, m: int, cfg: MpcConfig) -> None:
        self.n, self.m, self.cfg = n, m, cfg
        self.layout = qp_layout(n, m)
        self.nv, self.nr = self.layout.nv, self.layout.nr
        (a_mat, self.a_rows, self.a_cols), (p_mat, self.p_rows, self.p_cols) = _templates(n, m)
        self.d_a, self.d_p = np.zeros((self.nr, self.nv)), np.zeros((self.nv, self.nv))
        self.q, self.lo, self.hi = np.zeros(self.nv), np.zeros(self.nr), np.zeros(self.nr)
        self.buffers = QpBuffers(self.d_a, self.d_p, self.q, self.lo, self.hi)
        self.ax, self.px = np.zeros(len(self.a_rows)), np.zeros(len(self.p_rows))
        self.az = np.zeros(self.nr)
        self.prob = osqp.OSQP()
        self.prob.setup(
            p_mat.copy(),
            self.q,
            a_mat.copy(),
            -np.ones(self.nr),
            np.ones(self.nr),
            verbose=False,
            eps_abs=cfg.osqp_eps,
            eps_rel=cfg.osqp_eps,
            max_iter=cfg.osqp_max_iter,
            polishing=False,
            warm_starting=True,
            check_termination=cfg.osqp_check_every,
            eps_prim_inf=cfg.osqp_eps,
            eps_dual_inf=cfg.osqp_eps,
            rho=cfg.osqp_rho,
            scaling=cfg.osqp_scaling,
            adaptive_rho_interval=cfg.osqp_rho_interval,
            adaptive_rho_tolerance=cfg.osqp_rho_tolerance,
        )
        self.solver = self.prob._solver  # the compiled workspace behind the Python wrapper
        self.cbf_rows = slice(self.layout.cbf, self.nr)

    @staticmethod
    def weights(cfg: MpcConfig, vehicle) -> np.ndarray:
        """The array of :class:`QpWeights` the kernel reads (in its field order)."""
        return np.array(QpWeights.of(cfg, vehicle))

    def load(self, pd: ProblemData, cst: np.ndarray, w: np.ndarray) -> None:
        """Linearise around ``pd.xbar``/``pd.ubar`` and push the data into OSQP."""
        fill_problem(self, pd, cst, w)
        gather(self.d_a, self.a_rows, self.a_cols, self.ax)
        gather(self.d_p, self.p_rows, self.p_cols, self.px)
        self.solver.update_data_vec(q=self.q, l=self.lo, u=self.hi)
        self.solver.update_data_mat(P_x=self.px, P_i=None, A_x=self.ax, A_i=None)

    def warm(self, pd: ProblemData) -> None:
        """Primal warm start from the nominal trajectory (slacks zero); the dual is OSQP's last."""
        z = np.zeros(self.nv)
        lay = self.layout
        z[: lay.u] = pd.xbar.ravel()
        z[lay.u : lay.ev] = pd.ubar.ravel()
        self.solver.warm_start(z, None)

    def residual_tol(self) -> float:
        """Largest row violation a solution of the loaded QP may have to be accepted."""
        return 10.0 * self.cfg.osqp_eps * (1.0 + largest_bound(self.lo))

    def solve(self):
        """Solve; returns (status string, solved cleanly, z, largest row violation)."""
        self.solver.solve()
        info = self.solver.info
        if info.status_val == osqp.SolverStatus.OSQP_SIGINT:  # OSQP caught a SIGINT
            raise SolveInterrupted("OSQP: MPC solve interrupted by SIGINT")
        ok = info.status_val == osqp.SolverStatus.OSQP_SOLVED
        z = self.solver.solution.x
        resid = 0.0
        if ok:
            a_times(self.ax, self.a_rows, self.a_cols, z, self.az)
            resid = max_violation(self.az, self.lo, self.hi)
        return info.status, ok, z, resid

    def solution(self) -> np.ndarray:
        """The last solution vector ``z`` (nv,)."""
        return self.solver.solution.x

    def split(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(states (N + 1, 4), inputs (N, 2)) of a solution vector."""
        lay = self.layout
        return z[: lay.u].reshape(-1, N_STATE), z[lay.u : lay.ev].reshape(-1, N_INPUT)

    def active_cbf(self, z: np.ndarray, tol: float = 1e-4) -> int:
        """Number of CBF rows at their bound (``z`` the last solution)."""
        return count_active(self.az, self.lo, self.cbf_rows.start, tol)
