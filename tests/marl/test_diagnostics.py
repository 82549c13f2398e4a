"""The learner's per-update diagnostics (marl/diagnostics.py) on known inputs, and in update()."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
import torch

from safe_rmm.marl import diagnostics, losses
from safe_rmm.marl.config import TrainConfig
from safe_rmm.marl.networks import Actor
from safe_rmm.marl.rollout import AgentTrajectory, EpisodeResult
from safe_rmm.marl.trainer import Learner


def test_explained_variance_of_perfect_constant_and_noisy_values():
    ret = torch.tensor([1.0, 2.0, 3.0, 4.0])
    assert diagnostics.explained_variance(ret, ret) == pytest.approx(1.0)
    assert diagnostics.explained_variance(ret, torch.full((4,), 2.5)) == pytest.approx(0.0)
    # residuals (1, -1, 1, -1): Var 4/3 against Var(ret) 5/3
    noisy = ret - torch.tensor([1.0, -1.0, 1.0, -1.0])
    assert diagnostics.explained_variance(ret, noisy) == pytest.approx(1 - 4 / 5)
    assert diagnostics.explained_variance(ret, -ret) < 0  # worse than a constant
    assert math.isnan(diagnostics.explained_variance(torch.ones(3), torch.zeros(3)))


def test_advantage_snr_is_the_t_statistic_per_action():
    adv = torch.tensor([1.0, 3.0, -1.0, -1.0, -1.0, 5.0])
    act = torch.tensor([0, 0, 1, 1, 1, 2])
    out = diagnostics.advantage_by_action(adv, act, 4)
    assert out["adv_mean"] == pytest.approx(1.0)
    # action 0: mean 2 against the batch's 1, std sqrt(2), n 2 -> 1 / (sqrt(2) / sqrt(2)) = 1
    assert out["adv_mean_0"] == pytest.approx(2.0)
    assert out["adv_snr_0"] == pytest.approx(1.0)
    # a common offset (a biased critic) does not change it
    shifted = diagnostics.advantage_by_action(adv + 10, act, 4)
    assert shifted["adv_snr_0"] == pytest.approx(1.0)
    assert shifted["adv_mean"] == pytest.approx(11.0)
    assert math.isnan(out["adv_snr_1"])  # no spread: the SNR is undefined, not infinite
    assert "adv_snr_2" not in out and "adv_snr_3" not in out  # taken fewer than twice
    assert [out[f"act_share_{k}"] for k in range(4)] == pytest.approx([2 / 6, 3 / 6, 1 / 6, 0])


def test_policy_shift_is_zero_for_the_behaviour_policy_and_grows_with_a_move():
    torch.manual_seed(0)
    actor = Actor(5, 3, 16)
    obs, mask = torch.randn(64, 5), torch.ones(64, 3, dtype=torch.int8)
    with torch.no_grad():
        dist = actor.dist(obs, mask)
        act = dist.sample()
        logp = dist.log_prob(act)
    same = diagnostics.policy_shift(actor, obs, mask, act, logp, 0.2)
    assert same == {"kl_final": pytest.approx(0.0, abs=1e-7), "clip_frac": 0.0}
    with torch.no_grad():
        actor.net[-1].bias += torch.tensor([2.0, 0.0, -2.0])
    moved = diagnostics.policy_shift(actor, obs, mask, act, logp, 0.2)
    assert moved["kl_final"] > 0.1 and moved["clip_frac"] > 0.5


def _results(n_actions: int, seed: int = 0) -> list[EpisodeResult]:
    rng = np.random.default_rng(seed)
    T, F, S = 30, 6, 4
    trajs = [
        AgentTrajectory(
            rng.normal(size=(T, F)).astype(np.float32),
            np.ones((T, n_actions), np.int8),
            rng.normal(size=(T, S)).astype(np.float32),
            rng.integers(0, n_actions, T),
            np.full(T, -np.log(n_actions), np.float32),
            rng.normal(size=T).astype(np.float32),
            np.zeros(F, np.float32),
            np.ones(n_actions, np.int8),
            np.zeros(S, np.float32),
            True,
        )
        for _ in range(3)
    ]
    return [EpisodeResult(0, trajs)]


def test_update_reports_every_diagnostic():
    learner = Learner(TrainConfig(keep_max_bias=0.0), 6, 4, 3, np.zeros(6), seed=0)
    out = learner.update(_results(3), 0)
    for key in (
        "explained_variance",
        "explained_variance_after",
        "kl_final",
        "clip_frac",
        "approx_kl",
        "entropy",
        "batch_rows",
        "adv_snr_0",
        "adv_mean_2",
        "act_share_1",
        "kl_to_init",
        "greedy_as_init",
    ):
        assert key in out, key
    assert out["batch_rows"] == 90
    assert sum(out[f"act_share_{k}"] for k in range(3)) == pytest.approx(1.0)
    assert out["kl_final"] > 0  # 8 epochs on a batch move the policy
    # the critic fits its own batch better after the update than the untrained one did
    assert out["explained_variance_after"] > out["explained_variance"]


def test_advantage_sign_reverses_the_actor_step():
    """With the sign flipped the first actor step goes the opposite way (same batch, seed)."""
    steps = {}
    for sign in (1, -1):
        cfg = TrainConfig(
            keep_max_bias=0.0, epochs=1, minibatches=1, advantage_sign=sign, entropy=0.0
        )
        learner = Learner(cfg, 6, 4, 3, np.zeros(6), seed=0)
        before = learner.actor.net[-1].bias.detach().clone()
        learner.update(_results(3), 0)
        steps[sign] = learner.actor.net[-1].bias.detach() - before
    # Adam's first step is lr * sign(gradient) per coordinate: exactly opposite
    torch.testing.assert_close(steps[-1], -steps[1])
    assert steps[1].abs().max() > 0


def test_kl_to_matches_the_closed_form_and_ignores_masked_actions():
    torch.manual_seed(0)
    actor, ref = Actor(5, 3, 16), Actor(5, 3, 16, first_bias=1.0)
    obs = torch.randn(8, 5)
    mask = torch.ones(8, 3, dtype=torch.int8)
    mask[:, 2] = 0
    with torch.no_grad():
        p = torch.softmax(actor.net(obs)[:, :2], -1)
        q = torch.softmax(ref.net(obs)[:, :2], -1)
        expected = (p * (p.log() - q.log())).sum(-1)
    torch.testing.assert_close(losses.kl_to(actor, ref, obs, mask).detach(), expected)
    assert torch.all(losses.kl_to(actor, actor, obs, mask).abs() < 1e-6)


def test_distance_to_init_is_zero_at_the_start_and_grows_with_a_move():
    torch.manual_seed(0)
    actor = Actor(5, 3, 16, first_bias=1.5)
    initial = copy.deepcopy(actor)
    obs, mask = torch.randn(64, 5), torch.ones(64, 3, dtype=torch.int8)
    same = diagnostics.distance_to(actor, initial, obs, mask)
    assert same == {"kl_to_init": pytest.approx(0.0, abs=1e-7), "greedy_as_init": 1.0}
    with torch.no_grad():
        actor.net[-1].bias += torch.tensor([-3.0, 0.0, 0.0])  # action 0 loses its lead
    moved = diagnostics.distance_to(actor, initial, obs, mask)
    assert moved["kl_to_init"] > 0.1 and moved["greedy_as_init"] < 0.5


def test_critic_warmup_keeps_the_actor_and_trains_the_critic():
    cfg = TrainConfig(keep_max_bias=0.0, critic_warmup=4, episodes=8)
    learner = Learner(cfg, 6, 4, 3, np.zeros(6), seed=0)
    actor0 = copy.deepcopy(learner.actor.state_dict())
    critic0 = copy.deepcopy(learner.critic.state_dict())
    warm = learner.update(_results(3), 2)  # episode 2 < 4: only the critic learns
    for k, v in learner.actor.state_dict().items():
        torch.testing.assert_close(v, actor0[k])
    assert any(not torch.equal(v, critic0[k]) for k, v in learner.critic.state_dict().items())
    assert warm["actor_moves"] == 0.0 and warm["kl_to_init"] == pytest.approx(0.0, abs=1e-7)
    moved = learner.update(_results(3, seed=1), 4)  # the warm-up is over
    assert moved["actor_moves"] == 1.0 and moved["kl_to_init"] > 0


def test_the_kl_penalty_holds_the_policy_nearer_its_start_and_anneals():
    dist = {}
    for weight in (0.0, 10.0):
        cfg = TrainConfig(keep_max_bias=1.5, kl_init=weight, episodes=10, kl_init_anneal=0.5)
        learner = Learner(cfg, 6, 4, 3, np.zeros(6), seed=0)
        dist[weight] = learner.update(_results(3), 0)["kl_to_init"]
    assert 0 < dist[10.0] < 0.5 * dist[0.0]
    cfg = TrainConfig(kl_init=2.0, episodes=10, kl_init_anneal=0.5)
    assert [cfg.kl_init_weight(e) for e in (0, 2, 5, 9)] == pytest.approx([2.0, 1.2, 0.0, 0.0])
