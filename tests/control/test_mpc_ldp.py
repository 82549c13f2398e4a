"""The least-distance form of the condensed QP (control/mpc_ldp.py) against DAQP on the QP itself.

Problems are those the default controller met in short seeded closed-loop episodes of both
scenarios (tests/control/conftest.recorded_solves). Tolerances: the LDP is the same strictly
convex QP in other coordinates, so the verdicts agree exactly and the solutions to 1e-7
(m/s^2, rad, slack units).
"""

from __future__ import annotations

import copy

import daqp
import numpy as np
import pytest

from safe_rmm.control.mpc import RobustMpcCbf
from safe_rmm.control.mpc_dense import DenseQpSolver
from safe_rmm.control.mpc_ldp import inverse_factor
from safe_rmm.control.mpc_model import MpcConfig
from tests.control.conftest import recorded_solves

DAQP_CFG = MpcConfig(solver="daqp")


@pytest.fixture(scope="module")
def problems() -> list:
    ctrl = RobustMpcCbf(cfg=MpcConfig(solver="osqp"))
    return [pd for pd, _ in recorded_solves(ctrl, "intersection", 4) + recorded_solves(
        RobustMpcCbf(cfg=MpcConfig(solver="osqp")), "highway", 3
    )]  # fmt: skip


def _block_spd(rng, nb: int, n: int) -> np.ndarray:
    """A random SPD matrix: a dense leading nb x nb block, a positive diagonal after it."""
    q = rng.normal(size=(nb, nb))
    h = np.diag(rng.uniform(0.5, 3.0, size=n))
    h[:nb, :nb] = q @ q.T + nb * np.eye(nb)
    return h


@pytest.mark.parametrize("nb, n", [(0, 5), (1, 4), (6, 6), (20, 50)])
def test_inverse_factor_inverts_the_cholesky_factor(nb, n):
    rng = np.random.default_rng(nb * 100 + n)
    for _ in range(5):
        h = _block_spd(rng, nb, n)
        linv, span = np.zeros((n, n)), np.zeros(n, dtype=np.int64)
        inverse_factor(h, linv, span)
        np.testing.assert_allclose(linv @ h @ linv.T, np.eye(n), atol=1e-10)
        assert np.all(np.triu(linv, 1) == 0.0)
        for c in range(n):  # nothing below a column's span, its last entry nonzero
            assert np.all(linv[span[c] :, c] == 0.0) and linv[span[c] - 1, c] != 0.0
        assert np.all(span[nb:] == np.arange(nb, n) + 1)  # the diagonal part stays diagonal


def _direct(qp: DenseQpSolver):
    """DAQP on the condensed QP as it is (its own LDP set-up): (exit flag, w)."""
    nw, kept = len(qp.f), qp.kept
    w, _, flag, _ = daqp.solve(
        qp.h,
        qp.f,
        np.ascontiguousarray(qp.ac[:kept]),
        np.concatenate((qp.xu, qp.bu[:kept])),
        np.concatenate((qp.xl, qp.bl[:kept])),
        np.zeros(nw + kept, dtype=np.int32),
        eps_prox=0.0,
    )
    return flag, np.asarray(w)


def test_the_ldp_has_the_qps_verdict_and_optimum(problems):
    ctrl = RobustMpcCbf(cfg=DAQP_CFG)
    verdicts, worst = {True: 0, False: 0}, 0.0
    for pd in problems[::2]:
        ctrl.reset(1)  # a fresh workspace: no warm start
        qp = ctrl.solvers[0]
        qp.load(copy.deepcopy(pd), ctrl.cst, ctrl.w)
        flag, w = _direct(qp)
        _, ok, _, _ = qp.solve()
        assert ok == (flag == 1), flag
        verdicts[ok] += 1
        if ok:
            worst = max(worst, float(np.abs(qp.w - w).max()))
    assert verdicts[True] >= 50 and verdicts[False] >= 5, verdicts
    assert worst <= 1e-7


def test_a_warm_start_changes_nothing_but_the_start(problems):
    """One workspace solving the recorded problems in order (each solve starts from the last
    one's active set) gives the cold solves' verdicts and plans."""
    warm, cold = RobustMpcCbf(cfg=DAQP_CFG), RobustMpcCbf(cfg=DAQP_CFG)
    warm.reset(1)
    started, worst = 0, 0.0
    for pd in problems:
        cold.reset(1)
        started += warm.solvers[0].has_start
        st_w, us_w, _ = warm.solve(0, copy.deepcopy(pd))
        st_c, us_c, _ = cold.solve(0, copy.deepcopy(pd))
        assert st_w == st_c
        if us_w is not None:
            worst = max(worst, float(np.abs(us_w - us_c).max()))
    assert started >= len(problems) // 2  # most solves did start warm
    assert worst <= 1e-7
