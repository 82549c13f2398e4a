"""Robust MAPPO losses: plain MAPPO when kappa = lambda_reg = 0, IBP soundness, worst target."""

import numpy as np
import pytest
import torch

from safe_rmm.marl import losses
from safe_rmm.marl.bounds import interval_bounds, observation_box, reachable_actions
from safe_rmm.marl.buffer import Batch
from safe_rmm.marl.config import TrainConfig
from safe_rmm.marl.networks import Actor, WorstQ
from safe_rmm.marl.trainer import Learner

F, S, A, B = 20, 11, 8, 64


def _batch(seed=0) -> Batch:
    g = torch.Generator().manual_seed(seed)
    mask = (torch.rand(B, A, generator=g) > 0.3).to(torch.int8)
    mask[:, 0] = 1
    return Batch(
        obs=torch.randn(B, F, generator=g),
        mask=mask,
        critic_in=torch.randn(B, S + F, generator=g),
        act=torch.zeros(B, dtype=torch.int64),
        logp=-torch.rand(B, generator=g) - 1,
        rew=torch.randn(B, generator=g),
        next_obs=torch.randn(B, F, generator=g),
        next_mask=mask.clone(),
        done=(torch.rand(B, generator=g) > 0.9).float(),
        adv=torch.randn(B, generator=g) * 3 + 1,
        ret=torch.randn(B, generator=g),
    )


def _plain_mappo_loss(actor, mb, clip, ent_coef):
    """An independent plain MAPPO actor loss (clipped surrogate on normalised A - entropy)."""
    logits = actor.net(mb.obs).masked_fill(mb.mask == 0, -1e9)
    logp_all = torch.log_softmax(logits, dim=1)
    logp = logp_all.gather(1, mb.act[:, None]).squeeze(1)
    adv = (mb.adv - mb.adv.mean()) / (mb.adv.std() + 1e-8)
    ratio = torch.exp(logp - mb.logp)
    surr = torch.min(ratio * adv, torch.clamp(ratio, 1 - clip, 1 + clip) * adv).mean()
    ent = -(logp_all.exp() * logp_all).sum(1).mean()
    return -surr - ent_coef * ent


def test_kappa_and_reg_zero_give_exactly_the_mappo_loss():
    cfg = TrainConfig(kappa_max=0.0, reg_weight=0.0)
    learner = Learner(cfg, F, S, A, np.ones(F, np.float32), seed=3)
    mb = _batch()
    mb.act = torch.distributions.Categorical(logits=learner.actor.logits(mb.obs, mb.mask)).sample()
    adv = losses.robust_advantage(mb.adv, torch.randn(B), kappa=0.0)
    ours, _ = losses.policy_loss(
        learner.actor, mb.obs, mb.mask, mb.act, mb.logp, adv, cfg.clip, cfg.entropy
    )
    ref = _plain_mappo_loss(learner.actor, mb, cfg.clip, cfg.entropy)
    assert torch.equal(adv, losses.normalise(mb.adv))  # the robust terms add exactly nothing
    # same loss as an independent implementation, up to float32 rounding of the entropy
    assert float(ours.detach()) == pytest.approx(float(ref.detach()), rel=1e-6, abs=1e-7)
    assert not cfg.robust


def test_kappa_changes_the_advantage():
    adv, q = torch.randn(B), torch.randn(B)
    assert not torch.allclose(losses.robust_advantage(adv, q, 0.5), losses.normalise(adv))


@pytest.mark.parametrize("eps", [0.0, 0.5, 3.0])
def test_ibp_bounds_are_sound_and_argmax_is_reachable(eps):
    torch.manual_seed(0)
    actor = Actor(F, A, 32)
    for layer in actor.net:  # larger weights than the init so bounds matter
        if isinstance(layer, torch.nn.Linear):
            torch.nn.init.normal_(layer.weight, std=0.5)
    scale = torch.zeros(F)
    scale[8:] = 0.1  # only "other vehicle" features may move
    obs = torch.randn(B, F)
    mask = torch.ones(B, A, dtype=torch.int8)
    mask[:, 5] = 0
    lo, hi = interval_bounds(actor.net, *observation_box(obs, eps, scale))
    reach = reachable_actions(actor, obs, mask, eps, scale)
    assert not reach[:, 5].any()
    for _ in range(200):
        delta = (torch.rand(B, F) * 2 - 1) * eps * scale
        if _ % 3 == 0:  # box vertices too
            delta = torch.sign(torch.randn(B, F)) * eps * scale
        out = actor.net(obs + delta)
        assert (out >= lo - 1e-5).all() and (out <= hi + 1e-5).all()
        pick = actor.logits(obs + delta, mask).argmax(1)
        assert reach[torch.arange(B), pick].all()
    if eps == 0:
        assert (reach.sum(1) >= 1).all()
        assert torch.allclose(lo, hi)


def test_worst_case_target_never_above_nominal():
    torch.manual_seed(1)
    actor, q_t = Actor(F, A, 32), WorstQ(F, A, 32)
    scale = torch.full((F,), 0.2)
    mb = _batch(1)
    for mode in ("ibp", "all"):
        y = losses.worst_case_target(
            q_t, actor, mb.next_obs, mb.next_mask, mb.rew, mb.done, 0.99, 2.0, scale, mode
        )
        with torch.no_grad():
            greedy = actor.logits(mb.next_obs, mb.next_mask).argmax(1)
            nominal = mb.rew + 0.99 * (1 - mb.done) * q_t(mb.next_obs)[torch.arange(B), greedy]
        assert (y <= nominal + 1e-6).all()
    y_ibp = losses.worst_case_target(
        q_t, actor, mb.next_obs, mb.next_mask, mb.rew, mb.done, 0.99, 2.0, scale, "ibp"
    )
    y_all = losses.worst_case_target(
        q_t, actor, mb.next_obs, mb.next_mask, mb.rew, mb.done, 0.99, 2.0, scale, "all"
    )
    assert (y_all <= y_ibp + 1e-6).all()  # min over a superset


def test_state_kl_is_nonnegative_and_grows_with_eps():
    torch.manual_seed(2)
    actor = Actor(F, A, 32)
    for layer in actor.net:
        if isinstance(layer, torch.nn.Linear):
            torch.nn.init.normal_(layer.weight, std=0.5)
    obs, mask = torch.randn(B, F), torch.ones(B, A, dtype=torch.int8)
    g = torch.Generator().manual_seed(0)
    small = losses.state_kl(actor, obs, mask, torch.full((F,), 0.01), 5, g)
    g = torch.Generator().manual_seed(0)
    big = losses.state_kl(actor, obs, mask, torch.full((F,), 0.5), 5, g)
    assert (small >= -1e-7).all() and (big >= -1e-7).all()
    assert big.mean() > small.mean()
    assert float(losses.state_kl(actor, obs, mask, torch.zeros(F), 3, g).abs().max()) < 1e-6


def test_robust_update_runs_and_changes_q():
    cfg = TrainConfig(kappa_max=0.5, reg_weight=0.1, epochs=1, minibatches=1)
    learner = Learner(cfg, F, S, A, np.full(F, 0.1, np.float32), seed=0)
    before = [p.clone() for p in learner.q.parameters()]
    mb = _batch()
    stats = learner._minibatch(mb, kappa=0.5, eps=2.0, gen=torch.Generator().manual_seed(0))
    assert {"q_loss", "reg", "policy_loss", "value_loss"} <= set(stats)
    assert any(not torch.equal(a, b) for a, b in zip(before, learner.q.parameters(), strict=True))
