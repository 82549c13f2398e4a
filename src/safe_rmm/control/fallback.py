"""Fallbacks that keep the barriers: the first stage's DT-CBF kept, before braking blindly.

When the robust MPC's QP has no solution, ``bench/fallbacks.py`` finds that most such QPs
become feasible once one barrier's *later* stages are dropped: with the input bounds, the decay
``b(X_{k+1}) >= (1 - gamma) b(X_k)`` cannot be planned for all N stages, while the next 0.1 s
can be kept. :func:`first_stage_solve` then solves the same problem (same robust intervals,
linearisation, cost, input / steering-rate / heading / speed / CLF rows) once more with every
barrier slot's DT-CBF row hard for the first stage only, its stages 1..N-1

* dropped (``mpc.fallback = "first_stage"``): the one-step condition of a CBF safety filter
  (the authors' N = 1 controller), or
* softened (``"soft_later"``): a slack per row with an exact penalty, so that the plan keeps
  the later decay wherever it can and violates it least where it cannot.

The plan is checked exactly like a full solve (:meth:`~safe_rmm.control.mpc_base.MpcCbfBase.
checked_solve`: a clean solve, the hard rows within tolerance, the *nonlinear* first-stage
DT-CBF within ``cbf_tol``) and applied with the mode's name as status (``fallback=False``).
Only when it fails too does the in-lane full braking of
:func:`~safe_rmm.control.mpc_base.fallback_command` apply. An ellipse box that already covers the
ego (``barrier_violated``) is left to braking. The relaxed QP is always solved by DAQP
(condensed, exact, never warm-started: one workspace serves every CAV), whatever
``mpc.solver`` the full solve used.

Opt-in, default ``"brake"``: measured with ``bench/fallbacks.py --compare``, both modes cut the
braking fallbacks but lower the smallest true barrier (the later stages are what make the plan
brake early).
"""

from __future__ import annotations

import daqp
import numpy as np

from safe_rmm.control.mpc_condense import condense, expand
from safe_rmm.control.mpc_dense import DAQP_STATUS, DenseQpSolver
from safe_rmm.control.mpc_fill import INF, fill_problem
from safe_rmm.control.mpc_layout import QpLayout, cbf_row
from safe_rmm.control.mpc_model import ProblemData
from safe_rmm.control.mpc_qp import max_violation

FIRST_STAGE = "first_stage"
SOFT_LATER = "soft_later"
SOFT_QUAD = 1e3  # quadratic cost of a later-stage barrier slack (row units, CBF_ROW_NORM)
SOFT_LIN = 1e2  # its linear cost: an exact penalty, no slack where the rows can hold


def later_rows(lay: QpLayout) -> np.ndarray:
    """Rows (sparse form) of every slot's DT-CBF of stages 1..N-1 (:func:`cbf_row`)."""
    return np.array(
        [cbf_row(lay, j, k) for j in range(lay.m) for k in range(1, lay.n)], dtype=np.int64
    )


def drop_later_stages(lo: np.ndarray, lay: QpLayout) -> None:
    """Free the DT-CBF rows of stages 1..N-1 of every slot in the row bounds ``lo`` (rows,).

    Their upper bounds are already infinite, so a row with both bounds infinite is left out
    of the condensed QP."""
    lo[later_rows(lay)] = -INF


class RelaxedQp(DenseQpSolver):
    """The condensed QP of :class:`DenseQpSolver` with every barrier slot's DT-CBF rows of
    stages 1..N-1 dropped (``soft=False``) or softened (``soft=True``: each such row gets a
    slack ``s >= 0`` costing ``SOFT_QUAD s^2 + SOFT_LIN s`` in the row's scaled units, so the
    plan keeps the later decay wherever it can and violates it least where it cannot); the
    first stage's rows stay hard in both. One workspace serves every CAV: no warm start."""

    warm_start = False

    def __init__(self, n: int, m: int, cfg, soft: bool) -> None:
        super().__init__(n, m, cfg)
        self.soft = soft
        self.lo_hard = np.zeros(self.nr)
        self.later = later_rows(self.layout)
        self.n_active = 0

    def load(self, pd: ProblemData, cst: np.ndarray, w: np.ndarray) -> None:
        """Linearise around ``pd.xbar``/``pd.ubar``, free the later barrier stages, condense
        (the freed rows' bounds are kept in ``lo_hard`` for the soft rows)."""
        fill_problem(self, pd, cst, w)
        self.lo_hard[:] = self.lo
        self.n_active = int(np.count_nonzero(pd.active))
        drop_later_stages(self.lo, self.layout)
        args = (self.buffers, self.sp, self.nx, self.condensed, self.rows, self.tm, self.t0)
        self.kept = condense(*args)

    def solve(self):
        """Solve; returns (status, solved cleanly, z, largest violation of the hard rows)."""
        if not self.soft:
            return super().solve()
        tm, t0, kept = self.tm, self.t0, self.kept
        nw = len(self.f)
        rows = self.soft_rows()
        ns = len(rows)
        a_soft = self.d_a[rows, : self.nx] @ tm + self.d_a[rows, self.nx :]
        off = self.d_a[rows, : self.nx] @ t0
        h2 = np.zeros((nw + ns, nw + ns))
        h2[:nw, :nw] = self.h
        h2[nw:, nw:] = np.eye(ns) * 2.0 * SOFT_QUAD
        f2 = np.concatenate((self.f, np.full(ns, SOFT_LIN)))
        a2 = np.zeros((kept + ns, nw + ns))
        a2[:kept, :nw] = self.ac[:kept]
        a2[kept:, :nw] = a_soft
        a2[kept:, nw:] = np.eye(ns)
        upper = np.concatenate((self.xu, np.full(ns, INF), self.bu[:kept], np.full(ns, INF)))
        lower = np.concatenate((self.xl, np.zeros(ns), self.bl[:kept], self.lo_hard[rows] - off))
        sol, _, flag, _ = daqp.solve(
            h2,
            f2,
            a2,
            upper,
            lower,
            np.zeros(nw + ns + kept + ns, dtype=np.int32),
            eps_prox=0.0,
            iter_limit=self.cfg.daqp_iter_limit,
        )
        status = DAQP_STATUS.get(int(flag), f"daqp exitflag {int(flag)}")
        if flag != 1:
            return status, False, self.z, 0.0
        expand(tm, t0, np.asarray(sol[:nw], dtype=float), self.d_a, self.sp, self.z, self.az)
        return status, True, self.z, max_violation(self.az, self.lo, self.hi)

    def soft_rows(self) -> np.ndarray:
        """Sparse-form row indices of the active slots' DT-CBF rows of stages 1..N-1."""
        return self.later[self.lo_hard[self.later] > -INF / 2]


def first_stage_solve(ctrl, k: int, scene, pd: ProblemData, status: str):
    """(status, plan (N, 2) or None, extra) of CAV ``k`` after its full problem ``pd`` failed
    with ``status``: the first-stage problem's checked plan (status ``"first_stage"``), or
    ``(status, None, {})`` unchanged when that fails too or an ellipse covers the ego.

    ``ctrl`` is a :class:`~safe_rmm.control.mpc.RobustMpcCbf` (its per-CAV solvers are swapped
    for this solve only, so their OSQP warm starts are untouched)."""
    if status == "barrier_violated":
        return status, None, {}
    solvers = getattr(ctrl, "solvers", None)
    n, m = ctrl.cfg.horizon, ctrl.slots()
    if solvers is None:
        raise ValueError(f"mpc.fallback={FIRST_STAGE!r} needs the QP controller robust_mpc")
    soft = ctrl.cfg.fallback == SOFT_LATER
    relaxed = ctrl.__dict__.get("_relaxed_qp")
    if relaxed is None or (relaxed.n, relaxed.m, relaxed.soft) != (n, m, soft):
        relaxed = RelaxedQp(n, m, ctrl.cfg, soft)
        ctrl._relaxed_qp = relaxed
    main = solvers[k]
    solvers[k] = relaxed
    try:
        st, us, extra = ctrl.checked_solve(k, scene, pd)
    finally:
        solvers[k] = main
    if us is None:
        return status, None, {}
    return ctrl.cfg.fallback, us, extra
