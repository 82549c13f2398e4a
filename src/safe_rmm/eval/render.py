"""Render a seeded episode to a GIF."""

from __future__ import annotations

from pathlib import Path

from safe_rmm.baselines.scripted import SCRIPTED
from safe_rmm.control.registry import make_controller
from safe_rmm.env.cav_env import CavEnv
from safe_rmm.env.render import write_gif
from safe_rmm.eval.episode import run_episode


def render_episode(cfg, noise: str, policy: str, controller: str, seed: int, out) -> Path:
    """Play one episode and write every decision step as a GIF frame to ``out``."""
    env = CavEnv(cfg, noise=noise, controller=make_controller(controller, cfg))
    frames: list = []
    run_episode(env, SCRIPTED[policy](), seed, frames=frames)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_gif(frames, str(out), fps=1.0 / cfg.env.decision_period)
    return out
