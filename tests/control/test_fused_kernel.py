"""The fused closed loop's kernel (control.fused_kernel.run_decision): a decision period is its
ticks in sequence, and a law it does not know is refused (its agreement with the generic path
is tests/env/test_fast_path.py)."""

from __future__ import annotations

import numpy as np
import pytest

import safe_rmm
from safe_rmm.control.base import FastLaw
from safe_rmm.control.fused import run_fused


def _episode(seed: int = 11):
    """A reset highway episode under lane keeping, and its fast law."""
    env = safe_rmm.make_env("highway", seed=seed)
    env.reset()
    law = env.controller.fast_law()
    assert law is not None
    return env, law


def test_a_decision_period_is_its_ticks_in_sequence():
    """Four ticks in one call end where four calls of one tick end, bit for bit, with the CAV
    speeds summed over the ticks and the clock after each tick."""
    (env_a, law_a), (env_b, law_b) = _episode(), _episode()
    dt = env_a.cfg.env.control_period
    start = env_a.world.state.copy()
    speed_sum, hits, u, times = run_fused(env_a.world, env_a.planner, law_a, 4, dt)
    parts = [run_fused(env_b.world, env_b.planner, law_b, 1, dt) for _ in range(4)]
    assert not np.array_equal(env_a.world.state, start)  # the vehicles moved
    assert env_a.world.state.tobytes() == env_b.world.state.tobytes()
    assert env_a.world.s.tobytes() == env_b.world.s.tobytes()
    assert np.array_equal(speed_sum, sum(p[0] for p in parts))
    assert np.array_equal(hits, sum(p[1] for p in parts))
    assert np.array_equal(u, parts[-1][2])
    assert times == [p[3][0] for p in parts] and env_a.world.time == times[-1]
    # negative control: one tick fewer ends elsewhere
    env_c, law_c = _episode()
    run_fused(env_c.world, env_c.planner, law_c, 3, dt)
    assert env_c.world.state.tobytes() != env_a.world.state.tobytes()


def test_an_unknown_law_code_is_refused():
    env, law = _episode()
    with pytest.raises(ValueError, match="unknown FastLaw code"):
        run_fused(env.world, env.planner, FastLaw(law.code + 99, law.params), 1, 0.05)
