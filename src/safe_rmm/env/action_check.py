"""Validation of the actions given to :meth:`CavEnv.step <safe_rmm.env.cav_env.CavEnv.step>`.

``step`` takes one action for every agent in ``env.agents`` (the CAVs still driving), each an
integer index of the action space whose entry in the agent's last ``action_mask`` is 1. Anything
else is refused with a :class:`ValueError` that says what was wrong: an unknown agent name, a
missing agent, an action outside ``0 .. n_actions - 1`` or one the mask rules out (a lane change
outside a change zone, or one the controller cannot start). An action for an agent that is
already done (crashed, arrived or timed out) is ignored, as PettingZoo wrappers often keep
sending them. ``env.check_masks = False`` lets a test send a masked action on purpose (the
planner then treats a masked lane change as keep-lane; the controller may still start it).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np


def check_actions(
    actions: Mapping,
    agents: Sequence[str],
    possible: Sequence[str],
    masks: Mapping[str, np.ndarray] | None,
    names: Sequence[str],
) -> dict[str, int]:
    """The validated ``{agent: action index}`` of every agent in ``agents``.

    Args:
        actions: what ``step`` was given.
        agents: the live agents; ``possible``: every agent name of the environment.
        masks: each live agent's last action mask (n_actions,) int8 (None: not checked).
        names: the action names, index-aligned with the action space.
    """
    if not isinstance(actions, Mapping):
        raise TypeError(f"step expects a dict {{agent: action}}, got {type(actions).__name__}")
    unknown = [a for a in actions if a not in possible]
    if unknown:
        raise ValueError(f"unknown agent(s) {unknown}; the agents are {list(possible)}")
    missing = [a for a in agents if a not in actions]
    if missing:
        raise ValueError(
            f"no action for {missing}: every agent in env.agents ({list(agents)}) "
            "needs one (0 = KEEP_LANE_MAX keeps the lane at full throttle)"
        )
    return {a: _one(a, actions[a], None if masks is None else masks[a], names) for a in agents}


def _one(agent: str, action, mask: np.ndarray | None, names: Sequence[str]) -> int:
    try:
        index = int(action)
    except (TypeError, ValueError):
        raise ValueError(f"{agent}: action {action!r} is not an action index") from None
    if index != action:
        raise ValueError(f"{agent}: action {action!r} is not an integer action index")
    if not 0 <= index < len(names):
        raise ValueError(
            f"{agent}: action {index} outside 0..{len(names) - 1} ({', '.join(names)})"
        )
    if mask is not None and not mask[index]:
        allowed = [f"{i} {names[i]}" for i in np.flatnonzero(mask)]
        raise ValueError(
            f"{agent}: action {index} ({names[index]}) is masked out now; allowed: "
            f"{', '.join(allowed)} (sample with env.action_space(agent)"
            ".sample(mask=obs[agent]['action_mask']))"
        )
    return index
