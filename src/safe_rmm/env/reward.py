"""Per-agent rewards (paper Eq. 1), every term reported separately.

For CAV j the own terms over one decision step are

* velocity ``w_velocity * v_j / v_limit`` (averaged over the step's control ticks),
* destination ``w_destination * (progress increment)`` plus ``arrival_bonus`` once on arrival,
  where progress is the covered fraction of the route from spawn to destination,
* collision ``-collision_penalty`` per collision onset of j,
* mpc ``-mpc_penalty * (share of the step's ticks at which j's controller fell back)``.

Agent i receives ``r_i = sum_j mu_ij own_j`` with ``mu_ii = own_weight + (1 - own_weight) / N``
and ``mu_ij = (1 - own_weight) / N`` otherwise: its own achievement and the team's, per term.
The efficiency return is the discounted sum of the velocity and destination terms only.
"""

from __future__ import annotations

import numpy as np
from pydantic import Field

from safe_rmm.config import Frozen

TERMS = ("velocity", "destination", "collision", "mpc")


class RewardConfig(Frozen):
    w_velocity: float = Field(0.1, ge=0, description="weight of v / v_limit per step")
    w_destination: float = Field(3.0, ge=0, description="reward for covering the whole route")
    arrival_bonus: float = Field(1.0, ge=0, description="one-off reward on reaching the goal")
    collision_penalty: float = Field(10.0, ge=0)
    mpc_penalty: float = Field(0.5, ge=0, description="penalty of a step spent in fallback")
    own_weight: float = Field(0.8, ge=0, le=1, description="mu: own versus team share")


def own_terms(cfg: RewardConfig, speed_frac: np.ndarray, progress_gain: np.ndarray,
              arrived: np.ndarray, collisions: np.ndarray, fallback_share: np.ndarray
              ) -> dict[str, np.ndarray]:
    """Own reward terms of every CAV over one step; each input and output has shape (n_cav,)."""
    return {
        "velocity": cfg.w_velocity * speed_frac,
        "destination": cfg.w_destination * progress_gain + cfg.arrival_bonus * arrived,
        "collision": -cfg.collision_penalty * collisions,
        "mpc": -cfg.mpc_penalty * fallback_share,
    }


def mix(cfg: RewardConfig, own: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Apply the mu weights: each agent gets its own share plus the team mean, per term."""
    w = cfg.own_weight
    return {k: w * v + (1.0 - w) * (v.sum() / v.size) for k, v in own.items()}
