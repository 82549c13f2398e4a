"""The environment's spaces (the PettingZoo contract) and the names of its actions.

Every agent observes ``{"observation": Box (n_features,), "action_mask": Box (n_actions,) int8}``
and acts in ``Discrete(n_actions)``; a centralised critic reads ``state()`` in a Box of
``n_vehicles * STATE_PER_VEHICLE + 1`` (:func:`~safe_rmm.env.view.critic_state`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from gymnasium import spaces

from safe_rmm.control.actions import action_names, coordinated_names
from safe_rmm.env import observation as obs_mod
from safe_rmm.env.sections import EnvSections
from safe_rmm.env.view import STATE_PER_VEHICLE


class EnvSpaces(NamedTuple):
    """One agent's observation and action spaces, the critic's state space, and the action
    names (index-aligned with the action space)."""

    observation: spaces.Dict
    action: spaces.Discrete
    state: spaces.Box
    action_names: list[str]


def env_spaces(cfg: EnvSections, n_vehicles: int) -> EnvSpaces:
    """The spaces of an environment with ``n_vehicles`` vehicles (CAVs and HDVs)."""
    n_actions = cfg.planner.n_actions
    names = (
        coordinated_names(cfg.planner.throttle_levels, cfg.planner.intent_levels)
        if cfg.planner.coordinated
        else action_names(cfg.planner.throttle_levels)
    )
    obs_space = spaces.Dict(
        {
            "observation": spaces.Box(
                -np.inf, np.inf, (obs_mod.n_features(cfg.observation),), np.float32
            ),
            "action_mask": spaces.Box(0, 1, (n_actions,), np.int8),
        }
    )
    state_space = spaces.Box(-np.inf, np.inf, (n_vehicles * STATE_PER_VEHICLE + 1,), np.float32)
    return EnvSpaces(obs_space, spaces.Discrete(n_actions), state_space, names)
