"""Render a seeded episode to a GIF."""

from __future__ import annotations

from pathlib import Path

from safe_rmm.env.render import write_gif
from safe_rmm.eval.envspec import EnvSpec
from safe_rmm.eval.episode import run_episode


def render_episode(cfg, noise: str, policy, controller: str, seed: int, out) -> Path:
    """Play one episode with ``policy(env)`` (a PolicySpec); each decision step is a GIF frame."""
    env = EnvSpec(cfg, noise, controller)()
    frames: list = []
    run_episode(env, policy(env), seed, frames=frames)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_gif(frames, str(out), fps=1.0 / cfg.env.decision_period)
    return out
