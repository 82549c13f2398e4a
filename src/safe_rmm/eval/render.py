"""Render a seeded episode to a GIF."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from safe_rmm.env.render import render_frame, write_gif
from safe_rmm.eval.envspec import EnvSpec
from safe_rmm.eval.episode import EpisodeRecord, run_episode


def play_frames(env, policy, seed: int, ellipses: bool = True, barrier_probe=None
                ) -> tuple[EpisodeRecord, list[np.ndarray]]:
    """Play one episode, returning its record and one frame per decision step (and the start).

    ``ellipses`` toggles the safety ellipses in the frames (:func:`render_frame`).
    """
    frames: list = []
    env.render = lambda: render_frame(env, ellipses=ellipses)  # this instance only
    try:
        record = run_episode(env, policy, seed, barrier_probe, frames=frames)
    finally:
        del env.render
    return record, frames


def render_episode(cfg, noise: str, policy, controller: str, seed: int, out,
                   ellipses: bool = True) -> Path:
    """Play one episode with ``policy(env)`` (a PolicySpec); each decision step is a GIF frame."""
    env = EnvSpec(cfg, noise, controller)()
    _, frames = play_frames(env, policy(env), seed, ellipses)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_gif(frames, str(out), fps=1.0 / cfg.env.decision_period)
    return out
