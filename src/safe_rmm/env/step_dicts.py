"""The per-agent dicts one ``step`` returns (PettingZoo): rewards, terminations, truncations and
infos of the CAVs not done before it, and the episode summary's share of that step.

A CAV terminates when it crashed or arrived; every CAV still driving is truncated at the
episode's time limit. ``infos[agent]`` holds its ``reward_terms`` (the named terms of
:func:`~safe_rmm.env.reward.term_dict`), ``perception_error``, ``controller`` (how its last
command was obtained), ``crashed``, ``arrived`` and ``progress`` (the covered share of the route).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from safe_rmm.env.reward import term_dict
from safe_rmm.env.summary import EpisodeSummary


class CavStep(NamedTuple):
    """One step's end, per CAV (n_cav,): reward terms (n_cav, n_terms), perception errors, and
    the crashed, arrived, route progress (share) and done-before-the-step flags as lists."""

    terms: list
    errors: np.ndarray
    crashed: list[bool]
    arrived: list[bool]
    progress: list[float]
    done: list[bool]


class StepDicts(NamedTuple):
    """The four dicts by agent, and the done flags (n_cav,) after the step."""

    rewards: dict
    terminations: dict
    truncations: dict
    infos: dict
    done: list[bool]


def step_dicts(
    agents: list[str],
    cav: CavStep,
    timeout: bool,
    ctrl_info: Callable[[int], dict],
    summary: EpisodeSummary,
) -> StepDicts:
    """The dicts of the CAVs not done (``agents`` the possible agents, index-aligned with
    ``cav``); ``ctrl_info(k)`` is CAV ``k``'s controller info; ``summary`` takes each one's
    reward terms and fallback."""
    rewards, terminations, truncations, infos = {}, {}, {}, {}
    done = list(cav.done)
    for k, agent in enumerate(agents):
        if done[k]:
            continue
        rewards[agent] = float(sum(cav.terms[k]))
        terminations[agent] = term = cav.crashed[k] or cav.arrived[k]
        truncations[agent] = timeout and not term
        infos[agent] = {
            "reward_terms": term_dict(cav.terms[k]),
            "perception_error": cav.errors[k],
            "controller": ctrl_info(k),
            "crashed": cav.crashed[k],
            "arrived": cav.arrived[k],
            "progress": cav.progress[k],
        }
        done[k] = term or timeout
        summary.add(
            k, infos[agent]["reward_terms"], infos[agent]["controller"].get("fallback", False)
        )
    return StepDicts(rewards, terminations, truncations, infos, done)
