"""The barrier-keeping fallbacks (``mpc.fallback``: first_stage, soft_later) on problems the
default controller found infeasible in closed loop (intersection, rand noise, random actions).

Each relaxed plan must keep every barrier slot's first-stage DT-CBF row of the *full* problem
(the row the fallback promises to keep) within the acceptance tolerance; the softened later
stages must be violated no more than where they are dropped; and the default stays ``brake``.
"""

from __future__ import annotations

import copy

import numpy as np
import pydantic
import pytest

import safe_rmm
from safe_rmm.baselines.scripted import SCRIPTED
from safe_rmm.control.fallback import RelaxedQp
from safe_rmm.control.mpc import RobustMpcCbf
from safe_rmm.control.mpc_layout import cbf_row
from safe_rmm.control.mpc_model import MpcConfig
from tests.control.conftest import recorded_solves


def _infeasible(seed: int, episode_time: float = 4.0) -> list:
    """Problems (before solving) that the default controller's QP found primal infeasible."""
    ctrl = RobustMpcCbf(cfg=MpcConfig(solver="daqp"))
    solves = recorded_solves(ctrl, "intersection", seed, episode_time)
    return [pd for pd, status in solves if status == "primal infeasible"]


@pytest.fixture(scope="module")
def problems() -> list:
    out = _infeasible(0)
    assert len(out) >= 10, len(out)
    return out


def _relaxed(pd, soft: bool):
    """(the solved relaxed QP or None, the controller) for problem ``pd``."""
    ctrl = RobustMpcCbf(cfg=MpcConfig(solver="daqp"))
    qp = RelaxedQp(ctrl.cfg.horizon, ctrl.slots(), ctrl.cfg, soft)
    qp.load(copy.deepcopy(pd), ctrl.cst, ctrl.w)
    status, ok, z, resid = qp.solve()
    return (qp if ok and resid <= qp.residual_tol() else None), ctrl


def _cbf_rows(qp, pd, stage0: bool) -> np.ndarray:
    ks = [0] if stage0 else list(range(1, qp.n))
    return np.array([cbf_row(qp.layout, j, k) for j in np.flatnonzero(pd.active) for k in ks], int)


@pytest.mark.parametrize("soft", [False, True])
def test_relaxed_plans_keep_every_first_stage_barrier_row(problems, soft):
    solved = 0
    for pd in problems:
        qp, _ = _relaxed(pd, soft)
        if qp is None:
            continue
        rows = _cbf_rows(qp, pd, stage0=True)
        assert (qp.az[rows] >= qp.lo_hard[rows] - qp.residual_tol()).all()
        solved += 1
    assert solved >= 0.5 * len(problems), (solved, len(problems))


def test_the_full_problems_are_infeasible_so_later_rows_are_violated(problems):
    """The negative control: no relaxed plan keeps all later rows (else the full QP was
    feasible), so the first-stage check above is the only barrier the fallback keeps."""
    for pd in problems:
        qp, _ = _relaxed(pd, soft=False)
        if qp is None:
            continue
        rows = _cbf_rows(qp, pd, stage0=False)
        assert (qp.az[rows] < qp.lo_hard[rows] - 1e-9).any()


def test_softened_later_stages_are_violated_no_more_than_dropped_ones(problems):
    compared = 0
    for pd in problems:
        hard_qp, _ = _relaxed(pd, soft=False)
        soft_qp, _ = _relaxed(pd, soft=True)
        if hard_qp is None or soft_qp is None:
            continue
        rows = _cbf_rows(soft_qp, pd, stage0=False)

        def violation(qp, rows=rows):
            return float(np.maximum(qp.lo_hard[rows] - qp.az[rows], 0.0).sum())

        assert violation(soft_qp) <= violation(hard_qp) + 1e-6
        compared += 1
    assert compared >= 5


@pytest.mark.parametrize("mode", ["first_stage", "soft_later"])
def test_closed_loop_uses_the_relaxed_plan_before_braking(mode):
    ctrl = RobustMpcCbf(cfg=MpcConfig(fallback=mode))
    statuses = []
    inner = ctrl.result

    def result(*a, **k):
        r = inner(*a, **k)
        statuses.append((r.status, r.fallback))
        return r

    ctrl.result = result
    env = safe_rmm.make_env("intersection", controller=ctrl, noise="rand", seed=0, episode_time=4.0)
    policy = SCRIPTED["random"]()
    policy.reset(0)
    obs, _ = env.reset(seed=0)
    while env.agents:
        obs, *_ = env.step(policy.act(obs))
    relaxed = [fb for st, fb in statuses if st == mode]
    assert relaxed and not any(relaxed)  # used, and not flagged as the braking fallback


def test_the_default_is_braking_and_a_bad_mode_is_refused():
    assert MpcConfig().fallback == "brake"
    with pytest.raises(pydantic.ValidationError, match="fallback"):
        MpcConfig(fallback="coast")
