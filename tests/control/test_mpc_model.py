"""A plan's nonlinear DT-CBF check (control/mpc_model.py, ProblemData.plan_check) against the
same quantities formed with numpy from the barrier along the rolled-out plan, on problems the
default controller met in closed loop (tests/control/conftest.recorded_solves)."""

from __future__ import annotations

import numpy as np
import pytest

from safe_rmm.control.barrier_config import STOP
from safe_rmm.control.mpc import RobustMpcCbf
from safe_rmm.control.mpc_bicycle import rollout
from safe_rmm.control.mpc_model import MpcConfig
from safe_rmm.control.mpc_slots import cbf_values
from tests.control.conftest import recorded_solves

DT, WB, GAMMA = 0.1, 2.7, 0.25


def _reference(pd, us):
    """(smallest first-stage residual, smallest ellipse barrier, smallest stopping barrier)."""
    val, _ = cbf_values(rollout(pd.x0, us, DT, WB), pd.cth, pd.sth, pd.iv, pd.par)
    res = val[:, 1:] - (1 - GAMMA) * val[:, :-1] - GAMMA * pd.shift[:, None]
    stop = pd.par[:, 4] == STOP
    out = [res[pd.active, 0].min()]
    for mask in (pd.active & ~stop, pd.active & stop):
        out.append(val[mask].min() if mask.any() else np.inf)
    return tuple(out)


@pytest.mark.parametrize("scenario", ["intersection", "highway"])
def test_plan_check_is_the_barrier_along_the_plan(scenario):
    rng = np.random.default_rng(3)
    problems = [pd for pd, _ in recorded_solves(RobustMpcCbf(cfg=MpcConfig()), scenario, 5)]
    seen = np.zeros(3, dtype=int)  # an ellipse slot, a stopping slot, a violated first stage
    for n, pd in enumerate(problems[::3]):
        if not pd.active.any():
            continue
        us = pd.ubar + rng.normal(0.0, (0.0, 0.3, 3.0)[n % 3], pd.ubar.shape)
        got = pd.plan_check(us, DT, WB, GAMMA)
        assert tuple(got) == _reference(pd, us)
        seen += (got.min_b < np.inf, got.min_stop < np.inf, got.residual < -0.02)
    assert seen.min() > 0, seen  # every kind was compared
