"""Scripted high-level policies: ``keep_lane_max`` (full throttle in lane) and ``random``.

A policy maps the observation dict of every live agent to an action dict. ``random`` draws
uniformly among the actions its mask allows, from its own seeded generator.
"""

from __future__ import annotations

import numpy as np


class KeepLaneMax:
    """Always ``KEEP_LANE_MAX`` (action 0)."""

    name = "keep_lane_max"

    def reset(self, seed: int | None = None) -> None:
        pass

    def act(self, observations: dict) -> dict:
        return {agent: 0 for agent in observations}


class RandomPolicy:
    """Uniform over the unmasked actions."""

    name = "random"

    def __init__(self) -> None:
        self.rng = np.random.default_rng()

    def reset(self, seed: int | None = None) -> None:
        self.rng = np.random.default_rng(seed)

    def act(self, observations: dict) -> dict:
        out = {}
        for agent, ob in observations.items():
            allowed = np.flatnonzero(ob["action_mask"])
            out[agent] = int(self.rng.choice(allowed))
        return out


SCRIPTED = {"keep_lane_max": KeepLaneMax, "random": RandomPolicy}
