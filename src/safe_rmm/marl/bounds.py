"""Interval bound propagation (IBP) through the actor, and the IBP-reachable action set.

For an input box [lo, hi], a linear layer maps centre c and radius r to (W c + b, |W| r), and a
monotone activation maps both ends; the result bounds every output the network can produce for
any input in the box (sound, possibly loose). Only the other-vehicle features are perturbed:
the box half-width is ``eps * scale`` with ``scale`` zero on the ego features.
"""

from __future__ import annotations

import torch
from torch import nn

MONOTONE = (nn.Tanh, nn.ReLU, nn.Sigmoid, nn.LeakyReLU, nn.Identity)


def interval_bounds(
    net: nn.Sequential, lo: torch.Tensor, hi: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Output bounds (B, out) of ``net`` for inputs in the box [lo, hi] (B, in)."""
    for layer in net:
        if isinstance(layer, nn.Linear):
            centre, radius = (hi + lo) / 2, (hi - lo) / 2
            centre = layer(centre)
            radius = radius @ layer.weight.abs().T
            lo, hi = centre - radius, centre + radius
        elif isinstance(layer, MONOTONE):
            lo, hi = layer(lo), layer(hi)
        else:
            raise TypeError(f"IBP does not support {type(layer).__name__}")
    return lo, hi


def observation_box(
    obs: torch.Tensor, eps: float, scale: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """The ε-box around observations (B, F): ``obs -+ eps * scale``."""
    half = eps * scale
    return obs - half, obs + half


def reachable_actions(
    actor, obs: torch.Tensor, mask: torch.Tensor, eps: float, scale: torch.Tensor
) -> torch.Tensor:
    """Bool (B, A): actions the actor could rank first under some perturbation in the box.

    ``a`` is reachable iff it is allowed and its upper logit bound reaches the largest lower
    bound among the allowed actions. The nominal greedy action is always reachable.
    """
    lo, hi = interval_bounds(actor.net, *observation_box(obs, eps, scale))
    allowed = mask > 0
    best_lo = torch.where(allowed, lo, torch.full_like(lo, -torch.inf)).max(dim=1).values
    return allowed & (hi >= best_lo[:, None])
