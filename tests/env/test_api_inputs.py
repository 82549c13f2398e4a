"""The Python API as users reach for it: a controller by name, actions checked (unknown,
missing, out of range and masked ones refused), the action names, mask-aware sampling."""

from __future__ import annotations

import numpy as np
import pytest

import safe_rmm
from safe_rmm.control.mpc import RobustMpcCbf


def test_a_controller_by_registry_name():
    env = safe_rmm.make_env("intersection", controller="robust_mpc", seed=0)
    assert isinstance(env.controller, RobustMpcCbf)
    obs, _ = env.reset(seed=0)
    obs, *_ = env.step({a: 0 for a in env.agents})
    assert set(obs) == set(env.agents)
    with pytest.raises(ValueError, match=r"controller: unknown 'robust'; choose from"):
        safe_rmm.make_env("intersection", controller="robust")
    with pytest.raises(TypeError, match="controller: expected a name"):
        safe_rmm.make_env("intersection", controller=3)
    assert "robust_mpc" in safe_rmm.CONTROLLERS


def test_action_names_are_exported():
    env = safe_rmm.make_env("highway", seed=0)
    assert env.action_names == safe_rmm.action_names(env.cfg.planner.throttle_levels)
    assert env.action_names[:4] == [
        "KEEP_LANE_MAX",
        "CHANGE_LANE_LEFT",
        "CHANGE_LANE_RIGHT",
        "KL_0",
    ]
    assert len(env.action_names) == env.action_space("cav_0").n
    assert (
        safe_rmm.KEEP_LANE_MAX,
        safe_rmm.CHANGE_LANE_LEFT,
        safe_rmm.CHANGE_LANE_RIGHT,
        safe_rmm.FIRST_LEVEL,
    ) == (0, 1, 2, 3)


def test_bad_actions_are_refused():
    env = safe_rmm.make_env("highway", seed=0)
    env.reset(seed=0)
    good = {a: 0 for a in env.agents}
    cases = [
        ({**good, "bogus": 0}, r"unknown agent\(s\) \['bogus'\]"),
        ({a: 0 for a in env.agents[1:]}, r"no action for \['cav_0'\]"),
        ({**good, "cav_0": 99}, r"cav_0: action 99 outside 0\.\.7"),
        ({**good, "cav_0": -1}, "outside"),
        ({**good, "cav_0": 1.5}, "not an integer action index"),
        ({**good, "cav_0": "left"}, "not an action index"),
    ]
    for actions, message in cases:
        with pytest.raises(ValueError, match=message):
            env.step(actions)
    with pytest.raises(ValueError, match="unknown agent 'bogus'"):
        env.action_space("bogus")
    assert env.steps == 0  # nothing was stepped


def test_a_masked_action_is_refused_and_sampling_respects_the_mask():
    env = safe_rmm.make_env("highway", seed=0)
    obs, _ = env.reset(seed=0)
    agent, mask = next((a, o["action_mask"]) for a, o in obs.items() if not o["action_mask"].all())
    masked = int(np.flatnonzero(mask == 0)[0])
    with pytest.raises(ValueError, match=rf"{agent}: action {masked} \(\w+\) is masked out now"):
        env.step({**{a: 0 for a in env.agents}, agent: masked})
    space = env.action_space(agent)
    draws = {int(space.sample(mask=mask)) for _ in range(200)}
    assert draws <= set(np.flatnonzero(mask).tolist()) and len(draws) > 1
    env.step({a: int(env.action_space(a).sample(mask=obs[a]["action_mask"])) for a in env.agents})
    assert env.steps == 1
