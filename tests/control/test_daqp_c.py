"""DAQP's C solver called from compiled code (control/daqp_c.py) against its Python wrapper.

The direct call must make the very calls ``daqp.solve`` makes, so every comparison is exact:
the same exit flag, iteration count, primal and dual bits, on random least-distance problems
(feasible, infeasible, at the iteration limit, cold and warm-started) and on the problems the
default controller meets in closed loop. A wrong struct layout (a field at another offset)
shows up as another problem, other settings or an unread result, which these comparisons catch.
"""

from __future__ import annotations

import copy

import daqp
import numpy as np
import pytest

from safe_rmm.control.daqp_c import DIRECT, Workspace, quadprog
from safe_rmm.control.mpc import RobustMpcCbf
from safe_rmm.control.mpc_model import MpcConfig
from tests.control.conftest import recorded_solves

pytestmark = pytest.mark.skipif(not DIRECT, reason="the struct layouts are for another daqp")

INF = 1e30


def _ldp(rng, n: int, g: int, feasible: bool = True):
    """(rows (g, n), upper, lower (n + g,)): a random least-distance problem; the simple bounds
    of the first half of ``x`` finite; infeasible: two rows bound the same direction apart."""
    rows = rng.normal(size=(g, n))
    upper = np.concatenate((np.full(n, INF), rng.uniform(-1.0, 1.0, g)))
    lower = np.concatenate((np.full(n, -INF), np.full(g, -INF)))
    upper[: n // 2], lower[: n // 2] = 2.0, -2.0
    if not feasible:
        rows[1] = rows[0]
        lower[n + 1], upper[n + 1] = upper[n] + 1.0, INF
    return rows, upper, lower


def _wrapped(rows, upper, lower, iter_limit: int, lam=None):
    start = {} if lam is None else {"dual_start": lam}
    x, _, flag, info = daqp.solve(
        None,
        None,
        rows,
        upper,
        lower,
        np.zeros(len(upper), dtype=np.int32),
        eps_prox=0.0,
        iter_limit=iter_limit,
        **start,
    )
    return int(flag), int(info["iterations"]), np.asarray(x), np.asarray(info["lam"])


def _direct(rows, upper, lower, iter_limit: int, lam=None):
    ws = Workspace(iter_limit).records()
    n, m = rows.shape[1], len(upper)
    x, duals = np.zeros(n), np.zeros(m) if lam is None else lam.copy()
    sense = np.zeros(m, dtype=np.int32)
    flag, iters = quadprog(ws, rows, upper, lower, sense, x, duals, lam is not None)
    return int(flag), int(iters), x, duals


def _same(a, b) -> None:
    assert a[:2] == b[:2]  # exit flag, iterations
    if a[0] == 1:
        assert np.array_equal(a[2], b[2]) and np.array_equal(a[3], b[3])


@pytest.mark.parametrize("n, g", [(4, 3), (20, 30), (50, 70)])
def test_direct_equals_the_wrapper_on_random_problems(n, g):
    rng = np.random.default_rng(n * 1000 + g)
    flags = set()
    for trial in range(20):
        rows, upper, lower = _ldp(rng, n, g, feasible=trial % 4 != 3)
        cold = _wrapped(rows, upper, lower, 1000)
        _same(_direct(rows, upper, lower, 1000), cold)
        flags.add(cold[0])
        if cold[0] == 1:  # warm from the optimum's duals, and from a perturbed problem's
            _same(
                _direct(rows, upper, lower, 1000, cold[3]),
                _wrapped(rows, upper, lower, 1000, cold[3]),
            )
            moved = upper + rng.uniform(0.0, 0.1, len(upper))
            _same(
                _direct(rows, moved, lower, 1000, cold[3]),
                _wrapped(rows, moved, lower, 1000, cold[3]),
            )
    assert flags == {1, -1}  # both verdicts were compared


def test_the_iteration_limit_reaches_the_solver():
    rng = np.random.default_rng(7)
    rows, upper, lower = _ldp(rng, 50, 70)
    full = _wrapped(rows, upper, lower, 1000)
    assert full[0] == 1 and full[1] > 3
    capped = _direct(rows, upper, lower, 2)
    assert capped[:2] == _wrapped(rows, upper, lower, 2)[:2] == (-4, 2)  # iteration limit


@pytest.fixture(scope="module")
def problems() -> list:
    ctrl = RobustMpcCbf(cfg=MpcConfig(solver="osqp"))
    return [pd for pd, _ in recorded_solves(ctrl, "intersection", 4)]


def test_the_controllers_solves_are_the_wrappers_bits(problems):
    """Two workspaces, one direct and one through ``daqp.solve``, solve the recorded problems
    in order (each warm from its own last solve): the same statuses and plans, bit for bit."""
    direct, wrapped = RobustMpcCbf(cfg=MpcConfig()), RobustMpcCbf(cfg=MpcConfig())
    direct.reset(1)
    wrapped.reset(1)
    wrapped.solvers[0].direct = False
    solved = warm = 0
    for pd in problems:
        warm += direct.solvers[0].has_start
        st_d, us_d, _ = direct.solve(0, copy.deepcopy(pd))
        st_w, us_w, _ = wrapped.solve(0, copy.deepcopy(pd))
        assert st_d == st_w
        assert (us_d is None) == (us_w is None)
        if us_d is not None:
            solved += 1
            assert np.array_equal(us_d, us_w)
    assert solved >= 20 and warm >= len(problems) // 2
