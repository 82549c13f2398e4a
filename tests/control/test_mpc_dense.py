"""DAQP on the condensed QP against OSQP on the sparse QP, on problems recorded in closed loop.

The problems are those the default OSQP controller met in short seeded episodes of both
scenarios (rand noise, random actions), plus a known infeasible one (a standing vehicle 9 m
ahead at 15 m/s). Stated tolerances:

* against OSQP solved tightly (eps 1e-6): the same verdict wherever OSQP gives one (solved or
  primal infeasible), and the inputs of every plan within 1e-3 (m/s^2, rad): it is one strictly
  convex QP with one optimum;
* against the default OSQP (eps 1e-3, the reference controller): the same verdict, except
  where OSQP accepted a plan within its tolerance that DAQP proves infeasible; each such
  problem becomes feasible for DAQP once its inequality rows are relaxed by that tolerance.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest

from safe_rmm.control.mpc import RobustMpcCbf
from safe_rmm.control.mpc_condense import condense
from safe_rmm.control.mpc_dense import DaqpIo, DenseQpSolver, remember, starts_warm
from safe_rmm.control.mpc_fill import INF
from safe_rmm.control.mpc_model import MpcConfig, prepare
from tests.control.conftest import ClosedLoop, highway_road, recorded_solves

CLEAN = ("solved", "primal infeasible")


def _recorded(scenario: str, seed: int, episode_time: float = 4.0) -> list:
    """(problem before solving, OSQP status) of every solve of a short closed-loop episode."""
    return recorded_solves(RobustMpcCbf(cfg=MpcConfig(solver="osqp")), scenario, seed, episode_time)


def _infeasible() -> list:
    loop = ClosedLoop(highway_road(), (1, 20.0, 15.0), [(1, 29.0, 0.0, "idm")])
    ctrl = RobustMpcCbf(cfg=MpcConfig(solver="osqp"))
    ctrl.reset(1)
    scene = loop.scene()
    pd = prepare(
        scene.ego[0],
        scene.refs[0],
        ctrl.selections(scene)[0],
        ctrl.nominal(0, scene, scene.refs[0]),
        scene.road,
        ctrl.cfg,
        ctrl.barrier,
        scene.vehicle,
        ctrl.slots(),
    )
    return [(pd, "primal infeasible")]


@pytest.fixture(scope="module")
def problems() -> list:
    return _recorded("highway", 3) + _recorded("intersection", 4) + _infeasible()


def _solve(ctrl: RobustMpcCbf, pd):
    """(status, inputs or None) of ``ctrl``'s QP on a copy of ``pd`` (fresh workspace)."""
    ctrl.reset(1)
    status, us, _ = ctrl.solve(0, copy.deepcopy(pd))
    return status, us


def test_daqp_matches_tightly_solved_osqp(problems):
    tight = RobustMpcCbf(cfg=MpcConfig(solver="osqp", osqp_eps=1e-6, osqp_max_iter=20000))
    dense = RobustMpcCbf(cfg=MpcConfig(solver="daqp"))
    verdicts, worst = {True: 0, False: 0}, 0.0
    for pd, _ in problems[::3] + problems[-1:]:
        st_o, us_o = _solve(tight, pd)
        st_d, us_d = _solve(dense, pd)
        if st_o not in CLEAN:
            continue  # OSQP reached no verdict (iteration limit)
        assert (us_o is None) == (us_d is None), (st_o, st_d)
        verdicts[us_d is not None] += 1
        if us_d is not None:
            worst = max(worst, float(np.abs(us_o - us_d).max()))
    assert verdicts[True] >= 50 and verdicts[False] >= 1, verdicts
    assert worst <= 1e-3


def _feasible_relaxed(pd, tol: float) -> bool:
    """DAQP's verdict on ``pd`` with every finite inequality bound relaxed by ``tol``."""
    ctrl = RobustMpcCbf(cfg=MpcConfig(solver="daqp"))
    ctrl.reset(1)
    qp: DenseQpSolver = ctrl.solvers[0]
    qp.load(pd, ctrl.cst, ctrl.w)
    ineq = np.arange(qp.nr) >= qp.nx
    qp.lo[ineq & (qp.lo > -INF / 2)] -= tol
    qp.hi[ineq & (qp.hi < INF / 2)] += tol
    qp.kept = condense(qp.buffers, qp.sp, qp.nx, qp.condensed, qp.rows, qp.tm, qp.t0)
    return qp.solve()[1]


def test_daqp_verdicts_match_the_reference_osqp(problems):
    dense = RobustMpcCbf(cfg=MpcConfig(solver="daqp"))
    ref = RobustMpcCbf(cfg=MpcConfig(solver="osqp"))
    ref.reset(1)
    counts = {"same": 0, "borderline": 0}
    for pd, status in problems:
        if status not in CLEAN:
            continue
        st_d, us_d = _solve(dense, pd)
        if (status == "solved") == (us_d is not None):
            counts["same"] += 1
            continue
        assert status == "solved" and st_d == "primal infeasible", (status, st_d)
        ref.solvers[0].load(pd, ref.cst, ref.w)
        assert _feasible_relaxed(pd, ref.solvers[0].residual_tol())
        counts["borderline"] += 1
    assert counts["same"] >= 100 and counts["borderline"] <= 0.01 * counts["same"], counts


def test_daqp_plans_hold_every_row_exactly(problems):
    ctrl = RobustMpcCbf(cfg=MpcConfig(solver="daqp"))
    ctrl.reset(1)
    qp = ctrl.solvers[0]
    solved = 0
    for pd, _ in problems[::5]:
        qp.load(pd, ctrl.cst, ctrl.w)
        status, ok, z, resid = qp.solve()
        if ok:
            solved += 1
            assert resid <= 1e-6, status
            np.testing.assert_allclose(qp.d_a @ z, qp.az, atol=1e-9)
    assert solved >= 20


def test_a_warm_start_needs_the_same_rows_and_ldp_size():
    """The duals of the last clean solve start the next one only for the same condensed rows
    and the same LDP size: an input's bound turning finite adds an LDP row on the same rows,
    and a dual vector one entry short would be read past its end."""
    io = DaqpIo.alloc(4, 10, 5)
    rows = np.array([3, 5, 7, 0, 0], dtype=np.int64)
    assert not starts_warm(io, rows, 3, 8)  # nothing solved yet
    remember(io, rows, 3, 8, True)
    assert starts_warm(io, rows, 3, 8)
    assert not starts_warm(io, rows, 3, 9)
    assert not starts_warm(io, rows, 2, 8)
    assert not starts_warm(io, np.array([3, 6, 7, 0, 0], dtype=np.int64), 3, 8)
    remember(io, rows, 3, 8, False)  # a failed solve leaves no start
    assert not starts_warm(io, rows, 3, 8)
