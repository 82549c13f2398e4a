"""The learner's PPO update: the KL early stop of ``train.target_kl``."""

from __future__ import annotations

import numpy as np
import pytest

from safe_rmm.eval.envspec import EnvSpec
from safe_rmm.marl.config import TrainConfig
from safe_rmm.marl.rollout import play_episode
from safe_rmm.marl.trainer import Learner
from safe_rmm.settings import load_config


@pytest.fixture(scope="module")
def episodes():
    cfg = load_config("intersection", sets=["scenario.episode_time=2"])
    env = EnvSpec(cfg, "none", "simple")()
    learner = Learner(TrainConfig(), env.observation_space("cav_0")["observation"].shape[0],
                      env.state_space.shape[0], env.n_actions, np.zeros(1), 0, 0.99)
    return [play_episode(env, learner.actor, s, 0.99) for s in (1, 2)], env


def _learner(env, **kw) -> Learner:
    obs_dim = env.observation_space("cav_0")["observation"].shape[0]
    return Learner(TrainConfig(lr_actor=0.05, **kw), obs_dim, env.state_space.shape[0],
                   env.n_actions, np.zeros(obs_dim), 0, 0.99)


def test_without_target_kl_every_epoch_runs(episodes):
    results, env = episodes
    assert _learner(env).update(results, 0)["epochs"] == TrainConfig().epochs


def test_a_tiny_target_kl_stops_after_the_first_epoch(episodes):
    results, env = episodes
    out = _learner(env, target_kl=1e-9).update(results, 0)
    assert out["epochs"] == 1

