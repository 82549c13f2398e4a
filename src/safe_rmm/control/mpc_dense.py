"""The same QP as :mod:`~safe_rmm.control.mpc_qp`, condensed and solved by DAQP (dense, exact).

The QP is condensed to the inputs and slacks (:mod:`~safe_rmm.control.mpc_condense`: the states
eliminated exactly, the soft constraints still soft, every other row hard).

DAQP is a dual active-set method: its result is the exact optimum of the condensed QP, or a
verdict (``exitflag`` -1: infeasible). Only ``exitflag == 1`` counts as solved. It is handed
the QP as the least-distance problem of :mod:`~safe_rmm.control.mpc_ldp` (formed here with the
QP's block structure instead of densely by DAQP's set-up) and starts from the active set of
the CAV's last solve. The solution is expanded back to ``z`` so that the checks of
:class:`~safe_rmm.control.mpc.RobustMpcCbf` (row residuals, active CBF rows) read the very
same rows as with OSQP. The LDP, DAQP's C solver (:mod:`~safe_rmm.control.daqp_c`) and the
expansion run in one compiled call (:func:`solve_direct`); ``daqp.solve``, the Python
wrapper, makes the same C calls (the reference of the tests, and the path for a daqp version
whose structs :mod:`~safe_rmm.control.daqp_c` does not know).
"""

from __future__ import annotations

from typing import NamedTuple

import daqp
import numpy as np
from numba import njit

from safe_rmm.control.daqp_c import DIRECT, Workspace, quadprog
from safe_rmm.control.mpc_condense import Condensed, Sparsity, condense, expand, sparsity
from safe_rmm.control.mpc_fill import fill_problem
from safe_rmm.control.mpc_layout import N_INPUT, N_STATE, QpBuffers, qp_layout
from safe_rmm.control.mpc_ldp import Ldp, from_ldp, to_ldp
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


class DaqpIo(NamedTuple):
    """DAQP's buffers for an LDP of ``nw`` variables and at most ``m_max`` bounds and rows:
    ``sense`` (m_max,) int32, the solution ``v`` (nw,) and duals ``lam`` (m_max,); ``last``
    (rows,) the condensed rows of the last clean solve, ``size`` (2,) their number and the
    LDP's number of bounds and rows then (-1: no clean solve yet, or the last one failed),
    whose ``lam`` warm-starts the next solve of the same layout."""

    sense: np.ndarray
    v: np.ndarray
    lam: np.ndarray
    last: np.ndarray
    size: np.ndarray

    @staticmethod
    def alloc(nw: int, m_max: int, rows: int) -> DaqpIo:
        return DaqpIo(
            np.zeros(m_max, dtype=np.int32),
            np.zeros(nw),
            np.zeros(m_max),
            np.zeros(rows, dtype=np.int64),
            np.full(2, -1, dtype=np.int64),
        )


class Expansion(NamedTuple):
    """What :func:`expand` reads and writes, and the sparse-form bounds a solution is checked
    against (the arrays of :class:`DenseQpSolver`)."""

    tm: np.ndarray
    t0: np.ndarray
    w: np.ndarray
    d_a: np.ndarray
    sp: Sparsity
    z: np.ndarray
    az: np.ndarray
    lo: np.ndarray
    hi: np.ndarray


@njit(cache=True)
def starts_warm(io, rows, kept, m):
    """The last clean solve kept the same ``kept`` condensed rows ``rows`` and its LDP had the
    same ``m`` bounds and rows (an input's bound may turn finite on the same rows): its duals
    are those of the same constraints."""
    if io.size[0] != kept or io.size[1] != m:
        return False
    for r in range(kept):
        if rows[r] != io.last[r]:
            return False
    return True


@njit(cache=True)
def remember(io, rows, kept, m, ok):
    """Record the outcome of a solve of the condensed rows ``rows[:kept]`` with ``m`` LDP
    bounds and rows (``ok``: clean)."""
    if not ok:
        io.size[:] = -1
        return
    io.last[:kept] = rows[:kept]
    io.size[0], io.size[1] = kept, m


@njit(cache=True)
def solve_direct(cond, kept, rows, ldp, ws, io, warm_start, ex):
    """LDP of the condensed QP ``cond`` (``kept`` rows, their sparse-form indices ``rows``),
    DAQP's C solver on it (warm when ``warm_start`` and :func:`starts_warm`), and on success
    the solution expanded into ``ex``. Returns (DAQP exit flag, largest row violation)."""
    n_rows = to_ldp(cond, kept, ldp)
    m = cond.f.shape[0] + n_rows
    warm = warm_start and starts_warm(io, rows, kept, m)
    upper, lower = ldp.upper[:m], ldp.lower[:m]
    flag, _ = quadprog(ws, ldp.rows[:n_rows], upper, lower, io.sense[:m], io.v, io.lam, warm)
    remember(io, rows, kept, m, flag == 1)
    if flag != 1:
        return flag, 0.0
    return flag, finish(io.v, ldp, ex)


@njit(cache=True)
def finish(v, ldp, ex):
    """The condensed and sparse-form variables and rows (into ``ex``) of an LDP solution ``v``
    (nw,) of ``ldp``; returns the largest row violation."""
    from_ldp(v, ldp.linv, ldp.span, ldp.hf, ex.w)
    expand(ex.tm, ex.t0, ex.w, ex.d_a, ex.sp, ex.z, ex.az)
    return max_violation(ex.az, ex.lo, ex.hi)


class DenseQpSolver:
    """The condensed QP of horizon ``n`` and ``m`` slots, solved by DAQP (same interface as
    :class:`~safe_rmm.control.mpc_qp.QpSolver`: ``warm``, ``load``, ``residual_tol``,
    ``solve``, ``solution``, ``split``, ``active_cbf``). One workspace per CAV, fresh each
    episode (:meth:`~safe_rmm.control.mpc.RobustMpcCbf.reset`): its warm start never carries
    one episode into another."""

    warm_start = True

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
        self.rows = np.zeros(self.nr - self.nx, dtype=np.int64)
        self.tm, self.t0 = np.zeros((self.nx, nw)), np.zeros(self.nx)
        self.condensed = Condensed(self.h, self.f, self.xl, self.xu, self.ac, self.bl, self.bu)
        self.ldp = Ldp.alloc(nw, self.nr - self.nx + nw)
        self.w, self.z, self.az = np.zeros(nw), np.zeros(self.nv), np.zeros(self.nr)
        self.cbf_first = self.layout.cbf
        self.kept = 0
        self.io = DaqpIo.alloc(nw, len(self.ldp.upper), self.nr - self.nx)
        self.sp = sparsity(n, m)
        self.ex = Expansion(
            self.tm, self.t0, self.w, self.d_a, self.sp, self.z, self.az, self.lo, self.hi
        )
        self.direct = DIRECT  # DAQP's C solver from compiled code, else daqp.solve
        self.ws = Workspace(cfg.daqp_iter_limit).records() if DIRECT else None

    @property
    def has_start(self) -> bool:
        """The next solve may start from the last one's active set (a clean solve before)."""
        return bool(self.io.size[0] >= 0)

    def warm(self, pd: ProblemData) -> None:
        """Nothing to set: :meth:`solve` starts from the last solve's active set."""

    def load(self, pd: ProblemData, cst: np.ndarray, w: np.ndarray) -> None:
        """Linearise around ``pd.xbar``/``pd.ubar`` (:func:`fill`) and condense."""
        fill_problem(self, pd, cst, w)
        args = (self.buffers, self.sp, self.nx, self.condensed, self.rows, self.tm, self.t0)
        self.kept = condense(*args)

    def residual_tol(self) -> float:
        """The same acceptance bound on row violations as :class:`QpSolver` (OSQP's eps)."""
        return 10.0 * self.cfg.osqp_eps * (1.0 + largest_bound(self.lo))

    def solve(self):
        """Solve; returns (status string, solved cleanly, z, largest row violation).

        DAQP solves the LDP of :mod:`~safe_rmm.control.mpc_ldp`, warm-started (when
        :attr:`warm_start`) from the active set of this workspace's last clean solve if it
        kept the same rows: the optimum is the same (one strictly convex QP), found in fewer
        iterations."""
        if self.direct:
            args = (self.condensed, self.kept, self.rows, self.ldp, self.ws, self.io)
            flag, resid = solve_direct(*args, self.warm_start, self.ex)
        else:
            flag, resid = self.solve_wrapped()
        status = DAQP_STATUS.get(int(flag), f"daqp exitflag {int(flag)}")
        return status, flag == 1, self.z, resid

    def solve_wrapped(self) -> tuple[int, float]:
        """:func:`solve_direct` through ``daqp.solve``: (exit flag, largest row violation)."""
        kept, nw, io = self.kept, len(self.f), self.io
        n_rows = to_ldp(self.condensed, kept, self.ldp)
        rows, m = self.rows[:kept], nw + n_rows
        warm = {}
        if self.warm_start and starts_warm(io, rows, kept, m):
            warm["dual_start"] = io.lam[:m]
        v, _, flag, info = daqp.solve(
            None,
            None,
            self.ldp.rows[:n_rows],
            self.ldp.upper[:m],
            self.ldp.lower[:m],
            np.zeros(m, dtype=np.int32),
            eps_prox=0.0,
            iter_limit=self.cfg.daqp_iter_limit,
            **warm,
        )
        remember(io, rows, kept, m, flag == 1)
        if flag != 1:
            return int(flag), 0.0
        io.lam[:m] = info["lam"]
        return 1, finish(np.asarray(v, dtype=float), self.ldp, self.ex)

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
