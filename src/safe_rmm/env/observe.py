"""What the CAVs are handed after a decision: observations and action masks (the policy's input).

From the instant's :class:`~safe_rmm.env.perception.Percept`: :func:`~safe_rmm.env.view.
agent_view`'s features, masks and perception errors, the optional lane and conflict feature
blocks, the masks restricted by the controller (:attr:`~safe_rmm.control.base.Controller.
action_mask`) and, with coordinated actions, tiled over the intent levels.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from safe_rmm.control.lanes import LaneTable
from safe_rmm.env.perception import Percept
from safe_rmm.env.ticks import LoopParts, scene_now
from safe_rmm.env.view import agent_view, conflict_features, lane_block


class EpisodeView(NamedTuple):
    """What the observations need that stays the same all episode: the possible agents, the
    road's lane table and :func:`~safe_rmm.env.view.view_constants`."""

    agents: list[str]
    lanes: LaneTable
    constants: tuple


class Observed(NamedTuple):
    """The observations ``{agent: {"observation", "action_mask"}}`` of the CAVs not done, the
    perception errors (n_cav, n - 1, 4) of every CAV, and their route progress (n_cav,)."""

    obs: dict
    errors: np.ndarray
    progress: np.ndarray


class Views(NamedTuple):
    """What every CAV (done or not) would be handed from one percept: route progress (n_cav,),
    features (n_cav, F), action masks (one (A,) per CAV) and perception errors (n_cav, n - 1,
    4)."""

    progress: np.ndarray
    feats: np.ndarray
    masks: list
    errors: np.ndarray


def views(
    parts: LoopParts,
    percept: Percept,
    view: EpisodeView,
    done: np.ndarray,
    restrict: bool = True,
) -> Views:
    """The features and masks of every CAV from ``percept``; ``done`` (n_cav,) the CAVs whose
    masks the controller is not asked to restrict (``restrict`` False: none's)."""
    world, cfg, planner = parts.world, parts.cfg, parts.planner
    progress, feats, masks, errors, slots = agent_view(
        world.state,
        percept.truth,
        percept.perceived,
        percept.error,
        world.s,
        world.d,
        world.lane,
        world.crashed,
        planner.changing,
        world.time / cfg.scenario.episode_time,
        *view.constants,
    )
    if cfg.observation.lane_features:
        block = lane_block(cfg.observation, world, view.lanes, percept)
        feats = np.concatenate([feats, block], axis=1)
    if cfg.observation.conflict_features:
        block = conflict_features(cfg, world, slots, percept, planner.intent)
        feats = np.concatenate([feats, block], axis=1)
    narrow = parts.controller.action_mask  # None: the planner's masks stand
    if narrow is not None and restrict:
        scene = scene_now(parts, percept)
        masks = [m if done[k] else narrow(scene, k, m) for k, m in enumerate(masks)]
    if cfg.planner.coordinated:  # the same base mask at every intent level
        masks = planner.tile(np.asarray(masks))
    return Views(progress, feats, masks, errors)


def observe(parts: LoopParts, percept: Percept, view: EpisodeView, done: np.ndarray) -> Observed:
    """The observations at this instant; ``done`` (n_cav,) the CAVs left out."""
    progress, feats, masks, errors = views(parts, percept, view, done)
    obs = {
        a: {"observation": feats[k], "action_mask": masks[k]}
        for k, a in enumerate(view.agents)
        if not done[k]
    }
    return Observed(obs, errors, progress)
