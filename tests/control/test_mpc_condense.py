"""The condensation of the sparse-form QP (control/mpc_condense.py) on problems the OSQP
controller met in short closed-loop episodes of both scenarios
(tests/control/conftest.recorded_solves): the structured elimination against the dense one
written in numpy, and the structural nonzeros it visits against what ``fill`` writes."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from safe_rmm.control.mpc import RobustMpcCbf
from safe_rmm.control.mpc_dense import DenseQpSolver
from safe_rmm.control.mpc_fill import INF
from safe_rmm.control.mpc_model import MpcConfig
from tests.control.conftest import recorded_solves


@pytest.fixture(scope="module")
def problems() -> list:
    return [
        pd
        for scenario, seed in (("highway", 3), ("intersection", 4))
        for pd, _ in recorded_solves(RobustMpcCbf(cfg=MpcConfig(solver="osqp")), scenario, seed)
    ]


def test_condense_equals_the_dense_elimination(problems):
    """The structured :func:`condense` (T formed on the inputs only, the cost entry by entry)
    against the elimination written densely in numpy."""
    ctrl = RobustMpcCbf(cfg=MpcConfig(solver="daqp"))
    ctrl.reset(1)
    qp: DenseQpSolver = ctrl.solvers[0]
    nx = qp.nx
    for pd in problems[::7]:
        qp.load(copy.deepcopy(pd), ctrl.cst, ctrl.w)
        a_x, a_w = qp.d_a[:nx, :nx], qp.d_a[:nx, nx:]
        tm, t0 = np.linalg.solve(a_x, -a_w), np.linalg.solve(a_x, qp.lo[:nx])
        p = qp.d_p + qp.d_p.T - np.diag(np.diag(qp.d_p))
        pxx, pxw, pww = p[:nx, :nx], p[:nx, nx:], p[nx:, nx:]
        h = tm.T @ (pxx @ tm + pxw) + pxw.T @ tm + pww
        f = tm.T @ (pxx @ t0 + qp.q[:nx]) + pxw.T @ t0 + qp.q[nx:]
        np.testing.assert_allclose(qp.h, h, rtol=1e-10, atol=1e-9)
        np.testing.assert_allclose(qp.f, f, rtol=1e-10, atol=1e-9)
        np.testing.assert_allclose(qp.tm, tm, atol=1e-12)
        rows = qp.rows[: qp.kept]
        np.testing.assert_allclose(
            qp.ac[: qp.kept], qp.d_a[rows, :nx] @ tm + qp.d_a[rows, nx:], atol=1e-9
        )
        off = qp.d_a[rows, :nx] @ t0
        lo = qp.lo[rows]
        finite = lo > -INF / 2
        np.testing.assert_allclose(qp.bl[: qp.kept][finite], (lo - off)[finite], atol=1e-9)


def test_fill_writes_only_the_structural_nonzeros(problems):
    """The condensation and the residual visit only :func:`sparsity`'s entries: every nonzero
    that ``fill`` writes, in A and in P's stored (upper) triangle, must be one of them."""
    ctrl = RobustMpcCbf(cfg=MpcConfig(solver="daqp"))
    ctrl.reset(1)
    qp: DenseQpSolver = ctrl.solvers[0]
    sp = qp.sp
    in_a = np.zeros(qp.d_a.shape, dtype=bool)
    for r in range(qp.nr):
        in_a[r, sp.a_col[sp.a_ptr[r] : sp.a_ptr[r + 1]]] = True
    in_p = np.zeros(qp.d_p.shape, dtype=bool)
    in_p[sp.p_row, sp.p_col] = True
    for r in range(qp.nr):  # ascending within a row: the order of a dense sweep
        assert np.all(np.diff(sp.a_col[sp.a_ptr[r] : sp.a_ptr[r + 1]]) > 0)
    assert np.all(np.diff(sp.p_row * qp.nv + sp.p_col) > 0) and np.all(sp.p_row <= sp.p_col)
    written = 0
    for pd in problems[::4]:
        qp.load(copy.deepcopy(pd), ctrl.cst, ctrl.w)
        assert not np.any((qp.d_a != 0.0) & ~in_a)
        assert not np.any((qp.d_p != 0.0) & ~in_p)
        written += int(np.count_nonzero(qp.d_a))
    assert written > 0
