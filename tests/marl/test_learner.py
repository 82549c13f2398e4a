"""The learner's PPO update: the KL early stop of ``train.target_kl``, the learning-rate
schedule and the initial bias of KEEP_LANE_MAX."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from safe_rmm.eval.envspec import EnvSpec
from safe_rmm.marl.config import TrainConfig
from safe_rmm.marl.rollout import play_episode
from safe_rmm.marl.trainer import Learner
from safe_rmm.settings import load_config


@pytest.fixture(scope="module")
def episodes():
    cfg = load_config("intersection", sets=["scenario.episode_time=2"])
    env = EnvSpec(cfg, "none", "simple")()
    learner = Learner(
        TrainConfig(),
        env.observation_space("cav_0")["observation"].shape[0],
        env.state_space.shape[0],
        env.n_actions,
        np.zeros(1),
        0,
        0.99,
    )
    return [play_episode(env, learner.actor, s, 0.99) for s in (1, 2)], env


def _learner(env, **kw) -> Learner:
    obs_dim = env.observation_space("cav_0")["observation"].shape[0]
    kw = {"lr_actor": 0.05, **kw}
    return Learner(
        TrainConfig(**kw),
        obs_dim,
        env.state_space.shape[0],
        env.n_actions,
        np.zeros(obs_dim),
        0,
        0.99,
    )


def _rates(learner: Learner) -> dict[str, float]:
    return {k: opt.param_groups[0]["lr"] for k, opt in learner.opt.items()}


def test_constant_rates_stay(episodes):
    results, env = episodes
    learner = _learner(env, episodes=10, episodes_per_update=2)
    learner.update(results, 6)
    assert _rates(learner) == {"actor": 0.05, "critic": 1e-3, "q": 1e-3}


def test_linear_rates_fall_to_zero_with_the_episode(episodes):
    results, env = episodes
    learner = _learner(env, episodes=10, episodes_per_update=2, lr_schedule="linear")
    for episode, frac in ((0, 1.0), (6, 0.4), (8, 0.2)):
        before = {k: v.detach().clone() for k, v in learner.actor.state_dict().items()}
        learner.update(results, episode)
        rates = _rates(learner)
        assert rates["actor"] == pytest.approx(0.05 * frac)
        assert rates["critic"] == pytest.approx(1e-3 * frac)
        assert rates["q"] == pytest.approx(1e-3 * frac)
        moved = any(not torch.equal(before[k], v) for k, v in learner.actor.state_dict().items())
        assert moved  # a positive rate still trains
    # the rate depends on the episode only, so a learner that resumes at 8 gets it too
    fresh = _learner(env, episodes=10, episodes_per_update=2, lr_schedule="linear")
    fresh.update(results, 8)
    assert _rates(fresh) == _rates(learner)


def test_keep_max_bias_starts_action_zero_ahead(episodes):
    _, env = episodes
    obs_dim = env.observation_space("cav_0")["observation"].shape[0]
    obs = torch.randn(16, obs_dim)
    mask = torch.ones(16, env.n_actions)
    plain = _learner(env, keep_max_bias=0.0).actor.logits(obs, mask)
    biased = _learner(env, keep_max_bias=1.5).actor.logits(obs, mask)
    # same seed, same weights: only action 0 moves, by exactly the bias
    torch.testing.assert_close(biased[:, 1:], plain[:, 1:])
    torch.testing.assert_close(biased[:, 0], plain[:, 0] + 1.5)
    p = torch.softmax(biased, dim=1).mean(0)
    assert p[0] > 3 * p[1:].max()


def test_without_target_kl_every_epoch_runs(episodes):
    results, env = episodes
    assert _learner(env).update(results, 0)["epochs"] == TrainConfig().epochs


def test_a_tiny_target_kl_stops_after_the_first_epoch(episodes):
    results, env = episodes
    out = _learner(env, target_kl=1e-9).update(results, 0)
    assert out["epochs"] == 1
