"""A seed fixes an episode exactly, whatever was played before it on the same environment:
no solver warm start (primal, dual or rho) may cross from one episode to the next."""

import numpy as np
import pytest

from safe_rmm.baselines.scripted import SCRIPTED
from safe_rmm.eval.envspec import EnvSpec
from safe_rmm.settings import load_config


def _play(env, seed: int) -> list[np.ndarray]:
    policy = SCRIPTED["random"](env)
    policy.reset(seed)
    obs, _ = env.reset(seed=seed)
    out = [env.world.state.copy()]
    while env.agents:
        obs, *_ = env.step(policy.act(obs))
        out.append(env.world.state.copy())
    return out


@pytest.mark.parametrize("controller", ["robust_mpc", "pid_shield"])
def test_episode_does_not_depend_on_the_previous_one(controller):
    cfg = load_config("intersection", sets=["scenario.episode_time=2"])
    fresh = _play(EnvSpec(cfg, "rand", controller)(), 4)
    env = EnvSpec(cfg, "rand", controller)()
    _play(env, 3)
    again = _play(env, 4)
    assert len(fresh) == len(again)
    for a, b in zip(fresh, again, strict=True):
        np.testing.assert_array_equal(a, b)
