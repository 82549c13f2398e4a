"""The same QP as :mod:`~safe_rmm.control.mpc_qp`, condensed and solved by DAQP (dense, exact).

:func:`~safe_rmm.control.mpc_fill.fill` writes the sparse form (variables ``z = (X, w)``: states
X (4 (N + 1)), then ``w`` = inputs, CLF slacks and speed-cap slacks (5N), as laid out by
:mod:`~safe_rmm.control.mpc_layout`). Its first
4 (N + 1) rows (initial state, linearised dynamics) are equalities whose state block is unit
lower triangular (row r has a 1 on state r and otherwise only earlier states), so the states
are eliminated exactly: ``X = T w + t`` by forward substitution. The other rows become dense
rows in ``w`` (a row with no finite bound, an unused slot, is left out) and the cost
``0.5 z' P z + q' z`` becomes ``0.5 w' H w + f' w`` (H includes the states' part and the
1e-6 diagonal of every variable, so it is positive definite). Slack variables stay variables,
so the soft constraints (CLFs, speed cap) are soft exactly as in the sparse form; the CBF and
every other row stay hard.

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

from functools import cache
from typing import NamedTuple

import daqp
import numpy as np
from numba import njit

from safe_rmm.control.daqp_c import DIRECT, Workspace, quadprog
from safe_rmm.control.mpc_fill import INF, fill_problem
from safe_rmm.control.mpc_layout import N_INPUT, N_STATE, QpBuffers, pattern, qp_layout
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


class Sparsity(NamedTuple):
    """The structural nonzeros of the sparse form (:func:`~safe_rmm.control.mpc_layout.pattern`):
    row ``r`` of A has its columns ``a_col[a_ptr[r]:a_ptr[r + 1]]`` (ascending); P's stored
    triangle its entries (``p_row``, ``p_col``) in row-major order."""

    a_ptr: np.ndarray
    a_col: np.ndarray
    p_row: np.ndarray
    p_col: np.ndarray


@cache
def sparsity(n: int, m: int) -> Sparsity:
    """The :class:`Sparsity` of horizon ``n`` and ``m`` slots (built once per size)."""
    a_ent, p_ent = pattern(n, m)
    nr = qp_layout(n, m).nr
    a = sorted(set(a_ent))
    a_ptr = np.searchsorted(np.array([r for r, _ in a]), np.arange(nr + 1)).astype(np.int64)
    p = sorted(set(p_ent))
    return Sparsity(
        a_ptr,
        np.array([c for _, c in a], dtype=np.int64),
        np.array([r for r, _ in p], dtype=np.int64),
        np.array([c for _, c in p], dtype=np.int64),
    )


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
    from_ldp(io.v, ldp.linv, ldp.span, ldp.hf, ex.w)
    expand(ex.tm, ex.t0, ex.w, ex.d_a, ex.sp, ex.z, ex.az)
    return flag, max_violation(ex.az, ex.lo, ex.hi)


@njit(cache=True)
def condense(buf, sp, nx, out, rows, tm, t0):
    """Eliminate the states (the first ``nx`` rows and columns) of the sparse-form QP.

    ``buf`` is the :class:`~safe_rmm.control.mpc_layout.QpBuffers` as written by :func:`fill`,
    ``sp`` the :class:`Sparsity` of its size: only the structural nonzeros are visited, in the
    order a dense sweep meets them (so the sums are the same).
    Writes :class:`Condensed` ``out`` (the simple bounds from the rows with a single unit entry
    on one ``w``), the sparse-form index of each kept row into ``rows``, and ``X = T w + t``
    into ``tm`` (nx, nw) and ``t0`` (nx,); returns the number of kept rows.

    Only the first ``nu`` columns of ``w`` (the inputs) enter the dynamics, so the other
    columns of ``T`` are zero and are never formed; the cost's state block is used entry by
    entry (it is sparse: the lateral error's 2 x 2 per stage and the diagonal).
    """
    d_a, d_p, q, lo, hi = buf.d_a, buf.d_p, buf.q, buf.lo, buf.hi
    h, f, xl, xu, ac, bl, bu = out.h, out.f, out.xl, out.xu, out.ac, out.bl, out.bu
    nv = d_a.shape[1]
    nw, nr = nv - nx, d_a.shape[0]
    nu = 0  # the inputs: columns of w that the dynamics rows touch
    for r in range(nx):
        for c in range(nw - 1, nu - 1, -1):
            if d_a[r, nx + c] != 0.0:
                nu = c + 1
                break
    tm[:, :] = 0.0
    for r in range(nx):  # unit lower-triangular forward substitution: X_r = T_r w + t_r
        t0[r] = lo[r]
        for c in range(nu):
            tm[r, c] = -d_a[r, nx + c]
        for t in range(sp.a_ptr[r], sp.a_ptr[r + 1]):
            c = sp.a_col[t]
            if c >= r:
                break
            e = d_a[r, c]
            if e != 0.0:
                t0[r] -= e * t0[c]
                for cc in range(nu):
                    tm[r, cc] -= e * tm[c, cc]
    # z'Pz with X = T w + t: h = T'(Pxx T + Pxw) + Pxw'T + Pww, f = T'(Pxx t + qx) + Pxw't + qw
    pt = np.zeros((nx, nu))  # Pxx T
    y = q[:nx].copy()  # Pxx t + qx
    h[:, :] = 0.0
    f[:] = q[nx:]
    for t in range(sp.p_row.shape[0]):
        i, j = sp.p_row[t], sp.p_col[t]
        p = d_p[i, j]
        if p != 0.0:
            for side in range(2 if i != j else 1):  # P is symmetric, stored once
                a, b = (i, j) if side == 0 else (j, i)
                if a < nx and b < nx:
                    for c in range(nu):
                        pt[a, c] += p * tm[b, c]
                    y[a] += p * t0[b]
                elif a < nx:  # Pxw: in h twice (T'Pxw and its transpose), in f once
                    for c in range(nu):
                        h[c, b - nx] += p * tm[a, c]
                        h[b - nx, c] += p * tm[a, c]
                    f[b - nx] += p * t0[a]
                elif b >= nx:
                    h[a - nx, b - nx] += p
    for s in range(nx):
        for c in range(nu):
            e = tm[s, c]
            if e != 0.0:
                f[c] += e * y[s]
                for cc in range(nu):
                    h[c, cc] += e * pt[s, cc]
    xl[:] = -INF
    xu[:] = INF
    kept = 0
    for r in range(nx, nr):
        if lo[r] <= -INF / 2 and hi[r] >= INF / 2:
            continue
        n_x, n_w, col = 0, 0, -1
        for t in range(sp.a_ptr[r], sp.a_ptr[r + 1]):
            c = sp.a_col[t]
            if d_a[r, c] != 0.0:
                if c < nx:
                    n_x += 1
                else:
                    n_w, col = n_w + 1, c - nx
        if n_x == 0 and n_w == 1 and d_a[r, nx + col] == 1.0:  # a simple bound on w[col]
            xl[col], xu[col] = max(xl[col], lo[r]), min(xu[col], hi[r])
            continue
        off = 0.0
        for c in range(nw):
            ac[kept, c] = d_a[r, nx + c]
        for t in range(sp.a_ptr[r], sp.a_ptr[r + 1]):  # each row has a few state entries
            s = sp.a_col[t]
            if s >= nx:
                break
            e = d_a[r, s]
            if e != 0.0:
                off += e * t0[s]
                for c in range(nu):
                    ac[kept, c] += e * tm[s, c]
        bl[kept] = lo[r] - off if lo[r] > -INF / 2 else -INF
        bu[kept] = hi[r] - off if hi[r] < INF / 2 else INF
        rows[kept] = r
        kept += 1
    return kept


@njit(cache=True)
def expand(tm, t0, w, d_a, sp, z, az):
    """``z = (T w + t, w)`` and ``az = A z`` (the sparse-form rows over their structural
    nonzeros ``sp``, a :class:`Sparsity`), in plain loops (no BLAS: the same bits in every
    process)."""
    nx, nw = tm.shape
    for r in range(nx):
        s = t0[r]
        for c in range(nw):
            s += tm[r, c] * w[c]
        z[r] = s
    z[nx:] = w
    for r in range(d_a.shape[0]):
        s = 0.0
        for t in range(sp.a_ptr[r], sp.a_ptr[r + 1]):
            s += d_a[r, sp.a_col[t]] * z[sp.a_col[t]]
        az[r] = s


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
        from_ldp(np.asarray(v, dtype=float), self.ldp.linv, self.ldp.span, self.ldp.hf, self.w)
        expand(self.tm, self.t0, self.w, self.d_a, self.sp, self.z, self.az)
        return 1, max_violation(self.az, self.lo, self.hi)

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
