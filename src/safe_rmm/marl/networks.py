"""Actor, centralised critic and worst-case Q network (plain MLPs, so IBP is exact per layer).

Shapes: observations (B, F), global critic input (B, S + F), logits and Q values (B, A).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

MASKED = -1e9


def mlp(inp: int, out: int, hidden: int, out_gain: float) -> nn.Sequential:
    """Linear-Tanh-Linear-Tanh-Linear with orthogonal initialisation."""
    layers = [
        nn.Linear(inp, hidden),
        nn.Tanh(),
        nn.Linear(hidden, hidden),
        nn.Tanh(),
        nn.Linear(hidden, out),
    ]
    for layer in layers:
        if isinstance(layer, nn.Linear):
            gain = out_gain if layer is layers[-1] else np.sqrt(2)
            nn.init.orthogonal_(layer.weight, gain)
            nn.init.zeros_(layer.bias)
    return nn.Sequential(*layers)


class Actor(nn.Module):
    """Categorical policy pi(a | o) shared by all agents; masked actions get logit -1e9.

    ``first_bias`` [nats] starts action 0 that much above the others (the last layer's bias);
    the other initial logits are near 0 (orthogonal weights of gain 0.01).
    """

    def __init__(self, obs_dim: int, n_actions: int, hidden: int, first_bias: float = 0.0) -> None:
        super().__init__()
        self.net = mlp(obs_dim, n_actions, hidden, 0.01)
        if first_bias:
            with torch.no_grad():
                self.net[-1].bias[0] = first_bias

    def logits(self, obs: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        return torch.where(mask > 0, self.net(obs), torch.full((), MASKED))

    def dist(self, obs: torch.Tensor, mask: torch.Tensor) -> torch.distributions.Categorical:
        return torch.distributions.Categorical(logits=self.logits(obs, mask), validate_args=False)


class Critic(nn.Module):
    """Centralised value V(s, o_i): the global state plus the agent's own observation."""

    def __init__(self, in_dim: int, hidden: int) -> None:
        super().__init__()
        self.net = mlp(in_dim, 1, hidden, 1.0)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x).squeeze(-1)


class WorstQ(nn.Module):
    """Worst-case action values Q_(o, .) on the local observation."""

    def __init__(self, obs_dim: int, n_actions: int, hidden: int) -> None:
        super().__init__()
        self.net = mlp(obs_dim, n_actions, hidden, 1.0)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(obs)


class ValueNorm(nn.Module):
    """Running mean / variance of value targets (MAPPO's value normalisation)."""

    def __init__(self, beta: float = 0.999) -> None:
        super().__init__()
        self.beta = beta
        self.register_buffer("mean", torch.zeros((), dtype=torch.float64))
        self.register_buffer("sq", torch.zeros((), dtype=torch.float64))
        self.register_buffer("debias", torch.zeros((), dtype=torch.float64))

    def update(self, x: torch.Tensor) -> None:
        x = x.detach().double()
        self.mean.mul_(self.beta).add_((1 - self.beta) * x.mean())
        self.sq.mul_(self.beta).add_((1 - self.beta) * (x**2).mean())
        self.debias.mul_(self.beta).add_(1 - self.beta)

    def _stats(self) -> tuple[torch.Tensor, torch.Tensor]:
        d = self.debias.clamp(min=1e-5)
        mean, sq = self.mean / d, self.sq / d
        return mean, (sq - mean**2).clamp(min=1e-2).sqrt()

    def normalise(self, x: torch.Tensor) -> torch.Tensor:
        mean, std = self._stats()
        return ((x.double() - mean) / std).float()

    def denormalise(self, x: torch.Tensor) -> torch.Tensor:
        mean, std = self._stats()
        return (x.double() * std + mean).float()
