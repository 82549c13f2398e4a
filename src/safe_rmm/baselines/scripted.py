"""Scripted high-level policies: ``keep_lane_max`` (full throttle in lane), ``random`` and
``free_lane``.

A policy maps the observation dict of every live agent to an action dict. ``random`` draws
uniformly among the actions its mask allows, from its own seeded generator. ``free_lane`` is
full throttle plus a one-line lane choice from the observation's lane block: a reference for
what a learned policy could find on the same observation and controller.
Each class takes the environment (``cls(env)``); only ``free_lane`` reads it. The deterministic
ones that act on the observation alone (``keep_lane_max``, ``free_lane``) give one-hot
``probabilities`` for the policy adversary (noise ``adv_policy``); ``random`` gives none (its
draws are its own stream). The crossing-order
policies of the coordinated action set, ``first_come`` and ``order_oracle``, live in
:mod:`safe_rmm.baselines.coordination`.
"""

from __future__ import annotations

import numpy as np

from safe_rmm.control.actions import CHANGE_LANE_LEFT, CHANGE_LANE_RIGHT, KEEP_LANE_MAX
from safe_rmm.env.observation import PER_LANE, n_base


class KeepLaneMax:
    """Always ``KEEP_LANE_MAX`` (action 0)."""

    name = "keep_lane_max"

    def __init__(self, env=None) -> None:
        pass

    def reset(self, seed: int | None = None) -> None:
        pass

    def act(self, observations: dict) -> dict:
        return {agent: 0 for agent in observations}

    def probabilities(self, features: np.ndarray, masks: np.ndarray) -> np.ndarray:
        """One-hot (B, A) on action 0, whatever the observation (the policy adversary's probe:
        nothing to attack)."""
        return one_hot(np.zeros(len(features), dtype=int), np.shape(masks)[1])


class RandomPolicy:
    """Uniform over the unmasked actions."""

    name = "random"

    def __init__(self, env=None) -> None:
        self.rng = np.random.default_rng()

    def reset(self, seed: int | None = None) -> None:
        self.rng = np.random.default_rng(seed)

    def act(self, observations: dict) -> dict:
        out = {}
        for agent, ob in observations.items():
            allowed = np.flatnonzero(ob["action_mask"])
            out[agent] = int(self.rng.choice(allowed))
        return out


class FreeLane:
    """``KEEP_LANE_MAX``, but change lanes when the mask offers a change and the target lane's
    predicted free distance (lane block: ahead in ``lane_horizon`` seconds) beats the own
    lane's by ``margin`` [m]; the larger of the two sides wins.

    Needs ``observation.lane_features`` (the lane block) in the environment's config.
    """

    name = "free_lane"

    def __init__(self, env, margin: float = 10.0) -> None:
        obs = env.cfg.observation
        if not obs.lane_features:
            raise ValueError("free_lane needs observation.lane_features = true")
        self.start, self.margin = n_base(obs), margin / obs.pos_scale

    def reset(self, seed: int | None = None) -> None:
        pass

    def act(self, observations: dict) -> dict:
        return {
            agent: self.choose(ob["observation"], ob["action_mask"])
            for agent, ob in observations.items()
        }

    def probabilities(self, features: np.ndarray, masks: np.ndarray) -> np.ndarray:
        """One-hot (B, A) on the chosen actions (the policy adversary's probe: its harm is a
        changed choice)."""
        chosen = [self.choose(x, m) for x, m in zip(features, masks, strict=True)]
        return one_hot(np.asarray(chosen, dtype=int), np.shape(masks)[1])

    def choose(self, x: np.ndarray, mask: np.ndarray) -> int:
        """One agent's action from its observation ``x`` (F,) and ``mask`` (A,)."""
        own, left, right = (
            x[self.start + k * PER_LANE : self.start + (k + 1) * PER_LANE] for k in range(3)
        )
        best, action = own[2] + self.margin, KEEP_LANE_MAX
        for lane, change in ((left, CHANGE_LANE_LEFT), (right, CHANGE_LANE_RIGHT)):
            if mask[change] and lane[0] > 0 and lane[2] > best:
                best, action = lane[2], change
        return action


def one_hot(actions: np.ndarray, n_actions: int) -> np.ndarray:
    """(B, n_actions) rows with a 1 at ``actions`` (B,): a deterministic policy's probabilities."""
    out = np.zeros((len(actions), n_actions))
    out[np.arange(len(actions)), actions] = 1.0
    return out


def _first_come(env):
    from safe_rmm.baselines.coordination import FirstCome

    return FirstCome(env)


def _order_oracle(env):
    """The oracle with ``SAFE_RMM_ORACLE_BUDGET`` rollouts per episode (default 24; an
    environment variable so that it reaches evaluation worker processes)."""
    import os

    from safe_rmm.baselines.coordination import OrderOracle

    return OrderOracle(env, int(os.environ.get("SAFE_RMM_ORACLE_BUDGET", "24")))


SCRIPTED = {
    "keep_lane_max": KeepLaneMax,
    "random": RandomPolicy,
    "free_lane": FreeLane,
    "first_come": _first_come,
    "order_oracle": _order_oracle,
}
