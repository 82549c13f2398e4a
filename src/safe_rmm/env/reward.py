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

:func:`own_terms` and :func:`mix` define the terms on dicts of arrays; the environment computes
the same numbers, bit for bit, in one numba call per step (:func:`step_terms`).
"""

from __future__ import annotations

import numpy as np
from numba import njit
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


def own_terms(
    cfg: RewardConfig,
    speed_frac: np.ndarray,
    progress_gain: np.ndarray,
    arrived: np.ndarray,
    collisions: np.ndarray,
    fallback_share: np.ndarray,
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


def term_dict(row: list[float]) -> dict[str, float]:
    """``infos[agent]["reward_terms"]``: one agent's row of :func:`step_terms` by term name."""
    velocity, destination, collision, mpc = row  # the order of TERMS
    return {"velocity": velocity, "destination": destination, "collision": collision, "mpc": mpc}


def weights(cfg: RewardConfig) -> np.ndarray:
    """(6,) float64 packed weights for :func:`step_terms`: w_velocity, w_destination,
    arrival_bonus, collision_penalty, mpc_penalty, own_weight."""
    return np.array(
        [
            cfg.w_velocity,
            cfg.w_destination,
            cfg.arrival_bonus,
            cfg.collision_penalty,
            cfg.mpc_penalty,
            cfg.own_weight,
        ]
    )


@njit(cache=True)
def numpy_sum(v):
    """``v.sum()`` of a 1-D float64 array of at most 128 entries (one CAV per entry) exactly as
    numpy computes it: from 0.0, sequentially below 8 entries, else with eight accumulators
    (numpy's pairwise summation, whose first split is at 128), so that the kernels below give
    numpy's numbers bit for bit."""
    n = v.shape[0]
    if n > 128:
        raise ValueError("numpy_sum: at most 128 entries")
    if n < 8:
        res = 0.0
        for i in range(n):
            res += v[i]
        return 0.0 + res
    r = v[:8].copy()
    i = 8
    while i < n - n % 8:
        for j in range(8):
            r[j] += v[i + j]
        i += 8
    res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
    while i < n:
        res += v[i]
        i += 1
    return 0.0 + res


@njit(cache=True)
def step_terms(
    progress, last, done, arrived, speed_sum, ticks, speed_limit, lane, cav_idx, hits, fallback, w
):
    """Mixed reward terms of every CAV over one step, (n_cav, 4) in :data:`TERMS` order: the
    numbers of ``mix(cfg, own_terms(cfg, ...))``, bit for bit.

    Args:
        progress, last: (n_cav,) route progress after and before the step [0..1].
        done: (n_cav,) CAVs already finished before the step (their own terms are zero).
        arrived: (n_cav,) bool, set in place for CAVs whose progress reached 1.
        speed_sum: (n_cav,) speeds summed over the step's ``ticks`` control ticks [m/s].
        speed_limit: (n_lanes,) [m/s]; lane: (n,) lane of every vehicle; cav_idx: (n_cav,)
            world index of each CAV (the velocity term is relative to its lane's limit).
        hits: (n_cav,) collision onsets; fallback: (n_cav,) share of ticks in fallback.
        w: (6,) :func:`weights`.
    """
    m = progress.shape[0]
    own = np.zeros((4, m))
    for k in range(m):
        if done[k]:
            speed, gain, new, hit, fb = 0.0, 0.0, 0.0, 0.0, 0.0
        else:
            speed = speed_sum[k] / ticks / speed_limit[lane[cav_idx[k]]]
            gain = max(progress[k] - last[k], 0.0)
            new = 0.0
            if progress[k] >= 1.0:
                new = 1.0
                arrived[k] = True
            hit, fb = hits[k], fallback[k]
        own[0, k] = w[0] * speed
        own[1, k] = w[1] * gain + w[2] * new
        own[2, k] = -w[3] * hit
        own[3, k] = -w[4] * fb
    out = np.empty((m, 4))
    team = 1.0 - w[5]
    for t in range(4):
        mean = numpy_sum(own[t]) / m
        for k in range(m):
            out[k, t] = w[5] * own[t, k] + team * mean
    return out
