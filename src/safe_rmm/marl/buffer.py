"""Flatten agent trajectories into a training batch, with GAE advantages.

Per agent trajectory of T steps: values V_t for t = 0..T (V_T of the final state, zero when the
agent terminated rather than timed out), deltas r_t + gamma V_{t+1} - V_t, and
A_t = sum_k (gamma lambda)^k delta_{t+k}; returns R_t = A_t + V_t (denormalised values).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from safe_rmm.marl.rollout import AgentTrajectory


@dataclass
class Batch:
    """Flat tensors over all agent-steps (B rows)."""

    obs: torch.Tensor  # (B, F)
    mask: torch.Tensor  # (B, A)
    critic_in: torch.Tensor  # (B, S + F)
    act: torch.Tensor  # (B,)
    logp: torch.Tensor  # (B,)
    rew: torch.Tensor  # (B,)
    next_obs: torch.Tensor  # (B, F)
    next_mask: torch.Tensor  # (B, A)
    done: torch.Tensor  # (B,) 1 where the next state is terminal
    adv: torch.Tensor  # (B,)
    ret: torch.Tensor  # (B,)

    def __len__(self) -> int:
        return len(self.act)

    def rows(self, idx: torch.Tensor) -> Batch:
        return Batch(*(getattr(self, f)[idx] for f in self.__dataclass_fields__))


def gae(rew: np.ndarray, values: np.ndarray, gamma: float, lam: float) -> np.ndarray:
    """Advantages (T,) from rewards (T,) and values (T + 1,)."""
    adv = np.zeros(len(rew), dtype=np.float64)
    running = 0.0
    for t in range(len(rew) - 1, -1, -1):
        delta = rew[t] + gamma * values[t + 1] - values[t]
        running = delta + gamma * lam * running
        adv[t] = running
    return adv


def build_batch(trajs: list[AgentTrajectory], value_fn, gamma: float, lam: float) -> Batch:
    """Batch of all trajectories; ``value_fn(critic_in (N, S+F)) -> (N,)`` denormalised values."""
    parts: dict[str, list] = {k: [] for k in Batch.__dataclass_fields__}
    for tr in trajs:
        crit = np.concatenate([tr.state, tr.obs], axis=1)
        final = np.concatenate([tr.final_state, tr.final_obs])[None]
        values = value_fn(np.concatenate([crit, final]))
        if tr.terminated:
            values[-1] = 0.0
        adv = gae(tr.rew.astype(np.float64), values.astype(np.float64), gamma, lam)
        done = np.zeros(len(tr.act), np.float32)
        done[-1] = float(tr.terminated)
        for k, v in (
            ("obs", tr.obs),
            ("mask", tr.mask),
            ("critic_in", crit),
            ("act", tr.act),
            ("logp", tr.logp),
            ("rew", tr.rew),
            ("next_obs", np.concatenate([tr.obs[1:], tr.final_obs[None]])),
            ("next_mask", np.concatenate([tr.mask[1:], tr.final_mask[None]])),
            ("done", done),
            ("adv", adv),
            ("ret", adv + values[:-1]),
        ):
            parts[k].append(v)
    tensors = {k: torch.as_tensor(np.concatenate(v)) for k, v in parts.items()}
    for k in ("adv", "ret", "rew"):
        tensors[k] = tensors[k].float()
    return Batch(**tensors)
