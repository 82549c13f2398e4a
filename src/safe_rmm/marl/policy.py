"""A trained actor as a high-level policy for evaluation (greedy or sampled)."""

from __future__ import annotations

import numpy as np
import torch

from safe_rmm.marl.networks import Actor


class LearnedPolicy:
    """Acts with ``actor``: the most likely allowed action (``greedy``) or a sample.
    ``checkpoint`` names where the weights came from (``best@140``, ``last@200``)."""

    name = "learned"
    checkpoint = ""

    def __init__(self, actor: Actor, greedy: bool = True) -> None:
        self.actor, self.greedy = actor, greedy
        self.gen = torch.Generator().manual_seed(0)

    def reset(self, seed: int | None = None) -> None:
        self.gen = torch.Generator().manual_seed(int(seed or 0))

    def probabilities(self, features: np.ndarray, masks: np.ndarray) -> np.ndarray:
        """pi(. | o): the actor's action probabilities (B, A) of ``features`` (B, F) with
        ``masks`` (B, A) (the policy adversary's probe, :mod:`safe_rmm.env.policy_attack`)."""
        obs = torch.as_tensor(np.asarray(features, dtype=np.float32))
        with torch.no_grad():
            logits = self.actor.logits(obs, torch.as_tensor(np.asarray(masks)))
            return logits.softmax(1).double().numpy()

    def act(self, observations: dict) -> dict:
        if not observations:
            return {}
        agents = list(observations)
        obs = torch.as_tensor(np.stack([observations[a]["observation"] for a in agents]))
        mask = torch.as_tensor(np.stack([observations[a]["action_mask"] for a in agents]))
        with torch.no_grad():
            logits = self.actor.logits(obs, mask)
            if self.greedy:
                act = logits.argmax(1)
            else:
                act = torch.multinomial(logits.softmax(1), 1, generator=self.gen).squeeze(1)
        return {a: int(act[i]) for i, a in enumerate(agents)}
