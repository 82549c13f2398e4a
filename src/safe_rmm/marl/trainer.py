"""The (robust) MAPPO trainer — reads like the paper's Algorithm 1.

    for each batch of episodes:
        kappa, eps <- schedules(episode)
        trajectories <- rollout(actor, episode seeds)            # in parallel processes
        A_hat, R <- GAE(critic)                                   # centralised critic
        for epoch, minibatch:
            critic step        (Huber on normalised returns)
            worst-case Q step  (TD to min over IBP-reachable a')  # robust only
            actor step         (clipped surrogate on A_hat + kappa Q_, + lambda_reg L_reg
                                + beta_t KL(pi || pi_0); none while the critic warms up)
        diagnostics            (explained variance, advantage SNR per action, KL, entropy)

Every random choice derives from the run seed and the episode / update index, so a run resumed
from a checkpoint reproduces the uninterrupted run exactly.
"""

from __future__ import annotations

import copy

import numpy as np
import torch
from torch import nn

from safe_rmm.marl import diagnostics, losses
from safe_rmm.marl.buffer import Batch, build_batch
from safe_rmm.marl.config import TrainConfig
from safe_rmm.marl.networks import Actor, Critic, ValueNorm, WorstQ
from safe_rmm.marl.rollout import EpisodeResult
from safe_rmm.marl.schedules import ramp


class Learner:
    """Networks, optimisers and the update step.

    Args:
        obs_dim, state_dim, n_actions: sizes F, S, A.
        eps_scale: (F,) feature change per unit of perception error (0 on ego features).
        gamma: discount (the environment's, shared with the efficiency return).
    """

    def __init__(
        self,
        cfg: TrainConfig,
        obs_dim: int,
        state_dim: int,
        n_actions: int,
        eps_scale: np.ndarray,
        seed: int,
        gamma: float = 0.99,
    ) -> None:
        torch.manual_seed(seed)
        self.cfg, self.seed, self.gamma = cfg, seed, gamma
        self.obs_dim, self.n_actions = obs_dim, n_actions
        self.actor = Actor(obs_dim, n_actions, cfg.hidden, cfg.keep_max_bias)
        self.actor_init = copy.deepcopy(self.actor).requires_grad_(False)  # pi_0, never trained
        self.critic = Critic(state_dim + obs_dim, cfg.hidden)
        self.q = WorstQ(obs_dim, n_actions, cfg.hidden)
        self.q_target = WorstQ(obs_dim, n_actions, cfg.hidden)
        self.q_target.load_state_dict(self.q.state_dict())
        self.vnorm = ValueNorm()
        self.scale = torch.as_tensor(eps_scale, dtype=torch.float32)
        self.opt = {
            "actor": torch.optim.Adam(self.actor.parameters(), cfg.lr_actor, eps=1e-5),
            "critic": torch.optim.Adam(self.critic.parameters(), cfg.lr_critic, eps=1e-5),
            "q": torch.optim.Adam(self.q.parameters(), cfg.lr_q, eps=1e-5),
        }
        self.updates = 0

    @property
    def actor_shape(self) -> tuple[int, int, int]:
        return self.obs_dim, self.n_actions, self.cfg.hidden

    def modules(self) -> dict[str, nn.Module]:
        """What a checkpoint holds; ``actor_init`` too where it is a teacher's clone
        (:mod:`~safe_rmm.marl.imitation`), not the seed's initial actor."""
        out = {
            "actor": self.actor,
            "critic": self.critic,
            "q": self.q,
            "q_target": self.q_target,
            "vnorm": self.vnorm,
        }
        if self.cfg.imitate:
            out["actor_init"] = self.actor_init
        return out

    def values(self, critic_in: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            v = self.critic(torch.as_tensor(critic_in, dtype=torch.float32))
            return self.vnorm.denormalise(v).numpy().astype(np.float64)

    def schedules(self, episode: int) -> tuple[float, float]:
        cfg = self.cfg
        kappa = ramp(episode, cfg.episodes, cfg.ramp_start, cfg.kappa_max, cfg.kappa_schedule)
        eps = ramp(episode, cfg.episodes, cfg.ramp_start, cfg.eps_max) if cfg.robust else 0.0
        return kappa, eps

    def update(self, results: list[EpisodeResult], episode: int) -> dict:
        """One PPO update on the trajectories of ``results``; returns the mean loss statistics
        and the update's diagnostics (:mod:`safe_rmm.marl.diagnostics`)."""
        cfg = self.cfg
        kappa, eps = self.schedules(episode)
        self._set_learning_rates(episode)
        actor_moves = episode >= cfg.critic_warmup
        kl_w = cfg.kl_init_weight(episode)
        batch = build_batch(
            [t for r in results for t in r.trajectories], self.values, self.gamma, cfg.lam
        )
        before = {
            "explained_variance": diagnostics.explained_variance(batch.ret, batch.ret - batch.adv),
            "batch_rows": len(batch),
            **diagnostics.advantage_by_action(batch.adv, batch.act, batch.mask.shape[1]),
        }
        self.vnorm.update(batch.ret)
        gen = torch.Generator().manual_seed(self.seed * 1_000_003 + self.updates)
        logs: dict[str, list[float]] = {}
        size = max(1, len(batch) // cfg.minibatches)
        epochs = 0
        for _ in range(cfg.epochs):
            perm = torch.randperm(len(batch), generator=gen)
            kls = []
            for start in range(0, len(batch), size):
                mb = batch.rows(perm[start : start + size])
                for k, v in self._minibatch(mb, kappa, eps, gen, actor_moves, kl_w).items():
                    logs.setdefault(k, []).append(v)
                kls.append(logs["approx_kl"][-1])
            epochs += 1
            if cfg.target_kl > 0 and float(np.mean(kls)) > 1.5 * cfg.target_kl:
                break  # the policy moved far enough from the one that collected the batch
        self.updates += 1
        return {
            "kappa": kappa,
            "eps": eps,
            "kl_init_weight": kl_w,
            "actor_moves": float(actor_moves),
            "epochs": epochs,
            **{k: float(np.mean(v)) for k, v in logs.items()},
            **before,
            **self._after(batch),
        }

    def _after(self, batch: Batch) -> dict:
        """Diagnostics of the updated networks on the update's batch."""
        with torch.no_grad():
            values = self.vnorm.denormalise(self.critic(batch.critic_in))
        return {
            "explained_variance_after": diagnostics.explained_variance(batch.ret, values),
            **diagnostics.policy_shift(
                self.actor, batch.obs, batch.mask, batch.act, batch.logp, self.cfg.clip
            ),
            **diagnostics.distance_to(self.actor, self.actor_init, batch.obs, batch.mask),
        }

    def _set_learning_rates(self, episode: int) -> None:
        """Learning rates of the update that starts at ``episode`` (``lr_schedule``); a
        function of the episode only, so a resumed run gets the same ones."""
        cfg = self.cfg
        frac = 1.0 if cfg.lr_schedule == "constant" else max(1.0 - episode / cfg.episodes, 0.0)
        for name, lr in (("actor", cfg.lr_actor), ("critic", cfg.lr_critic), ("q", cfg.lr_q)):
            for group in self.opt[name].param_groups:
                group["lr"] = lr * frac

    def _minibatch(
        self,
        mb: Batch,
        kappa: float,
        eps: float,
        gen: torch.Generator,
        actor_moves: bool = True,
        kl_w: float = 0.0,
    ) -> dict:
        """Critic, worst-case Q and (when ``actor_moves``) actor steps on one minibatch;
        ``kl_w`` weighs the penalty on KL(pi || pi_0)."""
        cfg = self.cfg
        out = {
            "value_loss": self._step(
                "critic",
                self.critic,
                losses.value_loss(
                    self.critic(mb.critic_in), self.vnorm.normalise(mb.ret), cfg.value_huber
                ),
            )
        }
        q_sa = None
        if cfg.robust:
            target = losses.worst_case_target(
                self.q_target,
                self.actor,
                mb.next_obs,
                mb.next_mask,
                mb.rew,
                mb.done,
                self.gamma,
                eps,
                self.scale,
                cfg.wq_target,
            )
            q_pred = self.q(mb.obs).gather(1, mb.act[:, None]).squeeze(1)
            out["q_loss"] = self._step("q", self.q, nn.functional.huber_loss(q_pred, target))
            self._soft_update()
            with torch.no_grad():
                q_all = self.q_target(mb.obs)
            q_sa = q_all.gather(1, mb.act[:, None]).squeeze(1)
        adv = cfg.advantage_sign * losses.robust_advantage(mb.adv, q_sa, kappa)
        loss, diag = losses.policy_loss(
            self.actor, mb.obs, mb.mask, mb.act, mb.logp, adv, cfg.clip, cfg.entropy
        )
        if cfg.reg_weight > 0 and eps > 0:
            kl = losses.state_kl(self.actor, mb.obs, mb.mask, eps * self.scale, cfg.reg_steps, gen)
            reg = (losses.importance(q_all, mb.mask) * kl).mean()
            loss = loss + cfg.reg_weight * reg
            out["reg"] = float(reg.detach())
        if kl_w > 0:
            kl0 = losses.kl_to(self.actor, self.actor_init, mb.obs, mb.mask).mean()
            loss = loss + kl_w * kl0
            out["kl_init_loss"] = float(kl0.detach())
        if actor_moves:
            out["policy_loss"] = self._step("actor", self.actor, loss)
        else:
            out["policy_loss"] = float(loss.detach())
        return {**out, **diag}

    def _step(self, name: str, module: nn.Module, loss: torch.Tensor) -> float:
        opt = self.opt[name]
        opt.zero_grad()
        loss.backward()
        nn.utils.clip_grad_norm_(module.parameters(), self.cfg.max_grad_norm)
        opt.step()
        return float(loss.detach())

    def _soft_update(self) -> None:
        tau = self.cfg.tau
        with torch.no_grad():
            for p, tp in zip(self.q.parameters(), self.q_target.parameters(), strict=True):
                tp.mul_(1 - tau).add_(tau * p)
