"""An OSQP solve that OSQP reports as interrupted (it catches SIGINT during a solve and returns
status ``interrupted``) is never taken as a result or a fallback: it raises SolveInterrupted."""

from __future__ import annotations

from types import SimpleNamespace

import osqp
import pytest

import safe_rmm
from safe_rmm.control.registry import make_controller
from safe_rmm.errors import SolveInterrupted
from safe_rmm.settings import load_config

INTERRUPTED = SimpleNamespace(status="interrupted", status_val=osqp.SolverStatus.OSQP_SIGINT)


class _Interrupted:
    """Wraps an OSQP workspace: solves, then reports what OSQP reports after a SIGINT."""

    def __init__(self, inner):
        self._inner = inner

    def __getattr__(self, name):
        return self._inner.__getattribute__(name)

    def solve(self, *args, **kwargs):
        res = self._inner.solve(*args, **kwargs)
        return SimpleNamespace(x=getattr(res, "x", None), info=INTERRUPTED)

    @property
    def info(self):
        return INTERRUPTED


def _env(scenario: str, controller: str):
    cfg = load_config(scenario, None, ("mpc.solver=osqp",))  # the robust MPC through OSQP
    env = safe_rmm.make_env(scenario, config=cfg, controller=make_controller(controller, cfg))
    env.reset(seed=0)
    return env


def test_an_interrupted_mpc_solve_raises():
    env = _env("highway", "robust_mpc")
    for qp in env.controller.solvers:
        qp.solver = _Interrupted(qp.solver)
    with pytest.raises(SolveInterrupted, match="interrupted by SIGINT"):
        for _ in range(20):
            env.step({a: 0 for a in env.agents})


def test_an_interrupted_shield_solve_raises():
    env = _env("intersection", "pid_shield")
    shield = env.controller.shield
    shield.qp.solver = _Interrupted(shield.qp.solver)
    with pytest.raises(SolveInterrupted, match="interrupted by SIGINT"):
        for _ in range(200):
            env.step({a: 0 for a in env.agents})
            if not env.agents:
                break
