"""Train (robust) MAPPO on any PettingZoo ParallelEnv, through the same code path as the driving
scenarios (:class:`~safe_rmm.marl.run.TrainingRun`), without importing any driving code.

The env contract (what :func:`~safe_rmm.marl.rollout.play_episode` reads): observations
``{"observation": (F,) float32, "action_mask": (A,) int8}`` per agent, a discrete action space
of A actions, a global ``state()`` (S,) for the centralised critic with its ``state_space``, and
optionally ``episode_stats()`` (validation reads its ``collisions``).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from safe_rmm.marl.config import TrainConfig, with_retired, without_later
from safe_rmm.marl.run import TrainingRun


def env_dims(env) -> tuple[int, int, int]:
    """(F, S, A) of ``env``: observation features, global state size and number of actions."""
    agent = env.possible_agents[0]
    space = env.observation_space(agent)
    obs_dim = space["observation"].shape[0]
    n_actions = env.action_space(agent).n
    if space["action_mask"].shape != (n_actions,):
        raise ValueError(
            f"action_mask has shape {space['action_mask'].shape}, the action "
            f"space {n_actions} actions"
        )
    return obs_dim, env.state_space.shape[0], n_actions


def fingerprint(env_fn, seed: int, gamma: float, cfg: TrainConfig) -> str:
    """Identity of a generic training run, written into its checkpoints: the env factory's
    repr, seed, gamma and the train section (its retired fields at their retired values and its
    later fields at their defaults left out, so that runs saved before either keep theirs)."""
    train = with_retired(without_later(cfg.model_dump(mode="json")))
    blob = json.dumps(
        {"env": repr(env_fn), "seed": seed, "gamma": gamma, "train": train}, sort_keys=True
    )
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def train(
    env_fn,
    cfg: TrainConfig,
    out: str | Path,
    seed: int,
    gamma: float = 0.99,
    eps_scale: np.ndarray | None = None,
    progress: bool = False,
    teacher_fn=None,
) -> TrainingRun:
    """Train on episodes of ``env_fn()`` (a picklable zero-argument factory) into ``out``.

    Args:
        eps_scale: (F,) feature change per unit of perception error, for the robust terms
            (default: zeros, no perturbed features).
        teacher_fn: ``teacher_fn(env)`` -> the teacher of ``cfg.imitate``
            (:mod:`~safe_rmm.marl.imitation`).
    Returns:
        the finished run (its ``learner`` holds the trained networks).
    """
    dims = env_dims(env_fn())
    scale = np.zeros(dims[0], np.float32) if eps_scale is None else np.asarray(eps_scale)
    key = fingerprint(env_fn, seed, gamma, cfg)
    meta = {"env": repr(env_fn), "seed": seed, "fingerprint": key}
    run = TrainingRun(
        cfg,
        env_fn,
        out,
        seed,
        dims,
        scale,
        key,
        {"manifest.json": meta},
        gamma=gamma,
        progress=progress,
        teacher_fn=teacher_fn,
    )
    run.run()
    return run
