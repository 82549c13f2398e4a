"""The environment's parts and read-only views (env/env_base.py): unknown agents refused by the
spaces, no world before reset, this instant's percept (perceived = truth + error, own rows
exact), the last tick's results (none before a step, one per CAV after; after the fast path
built on demand from its commands, each info a fresh copy), the critic's state and the
episode's statistics, and closing a world that has something to close."""

from __future__ import annotations

import numpy as np
import pytest

import safe_rmm
from safe_rmm.control.base import ControlResult
from safe_rmm.env.summary import outcome


def _env(**kw):
    return safe_rmm.make_env("highway", noise="rand", seed=4, **kw)


def test_unknown_agents_and_a_world_before_reset_are_refused():
    env = _env()
    assert env.sim_time == 0.0
    with pytest.raises(RuntimeError, match="before reset"):
        env.world  # noqa: B018
    for space in (env.observation_space, env.action_space):
        assert space("cav_0") is not None
        with pytest.raises(ValueError, match="cav_0"):
            space("hdv_0")


def test_the_percept_is_truth_plus_error_with_exact_own_rows():
    env = _env()
    env.reset()
    env.step({a: 0 for a in env.agents})
    truth, seen, err = env.truth, env.perceived, env.error
    assert env.sim_time == env.world.time > 0.0
    assert np.array_equal(seen, truth[None] + err)
    assert np.abs(err).max() > 0.0  # the noise reaches the others
    for k, i in enumerate(env.world.cav_idx):
        assert not err[k, i].any()


def test_the_last_results_of_the_generic_path():
    env = _env()
    env.reset()
    assert env.last_results == []
    _, _, _, _, infos = env.step({a: 0 for a in env.agents})
    results = env.last_results
    assert len(results) == len(env.possible_agents)
    assert all(isinstance(r, ControlResult) for r in results)
    assert infos["cav_0"]["controller"] == results[0].as_info()


def test_the_fast_path_builds_its_results_only_when_asked():
    env = _env(fused=True)
    env.reset()
    _, _, _, _, infos = env.step({a: 0 for a in env.agents})
    assert env._results is None  # not built by the step
    u = env._fast_u.copy()
    results = env.last_results
    assert [r.u.tolist() for r in results] == u.tolist()
    assert env._results is results  # built once
    info = infos["cav_0"]["controller"]
    assert info == ControlResult(np.zeros(2)).as_info()
    env._results = None
    first = env._ctrl_info(0)
    first["status"] = "edited"
    assert env._ctrl_info(0) == info  # every info is a fresh copy


def test_the_critic_state_and_the_episode_statistics():
    env = _env()
    env.reset()
    state = env.state()
    assert state.dtype == np.float32 and state.shape == (env.n_vehicles * 9 + 1,)
    assert env.episode_stats() == outcome(env.world, env.arrived)


def test_close_ends_a_world_that_has_something_to_close():
    env = _env()
    env.reset()
    env.close()  # the built-in world has nothing to close
    closed = []
    env._world.close = lambda: closed.append(True)
    env.close()
    assert closed == [True]
