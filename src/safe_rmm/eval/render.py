"""Render a seeded episode to a GIF."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from safe_rmm.env.render import render_frame, write_gif
from safe_rmm.eval.envspec import EnvSpec
from safe_rmm.eval.episode import EpisodeRecord, run_episode


def play_frames(
    env, policy, seed: int, ellipses: bool = True, barrier_probe=None, caption: str = ""
) -> tuple[EpisodeRecord, list[np.ndarray]]:
    """Play one episode, returning its record and one frame per decision step (and the start).

    ``ellipses`` toggles the safety ellipses in the frames (:func:`render_frame`); ``caption``
    is written on every frame after the scenario (what plays, the noise, the seed).
    """
    frames: list = []
    env.render = lambda: render_frame(env, ellipses=ellipses, caption=caption)  # this instance
    try:
        record = run_episode(env, policy, seed, barrier_probe, frames=frames)
    finally:
        del env.render
    return record, frames


def episode_caption(policy, controller: str, noise: str, seed: int) -> str:
    """``keep_lane_max over robust_mpc | noise err_v | seed 3``; a method or the RULE planner
    by name (``policy`` a PolicySpec, or a label string)."""
    if isinstance(policy, str):
        what = policy
    elif policy.kind == "learned":
        what = f"learned ({policy.run}, {policy.checkpoint})"
    else:
        what = policy.name or policy.kind
    return f"{what} over {controller}  |  noise {noise}  |  seed {seed}"


def render_episode(
    cfg, noise: str, policy, controller: str, seed: int, out, ellipses: bool = True
) -> Path:
    """Play one episode with ``policy(env)`` (a PolicySpec); each decision step is a GIF frame."""
    env = EnvSpec(cfg, noise, controller)()
    _, frames = play_frames(
        env, policy(env), seed, ellipses, caption=episode_caption(policy, controller, noise, seed)
    )
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_gif(frames, str(out), fps=1.0 / cfg.env.decision_period)
    return out
