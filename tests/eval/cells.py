"""Hand-made result cells (as ``summarise`` and the reproduce command write them) and logs."""

from __future__ import annotations

import json

import numpy as np

from safe_rmm.eval.episode import EpisodeRecord
from safe_rmm.eval.evaluate import summarise

CONTROLLERS = {
    "safe_rmm": "robust_mpc",
    "safe_mm": "robust_mpc",
    "mcp": "pid_shield",
    "mp": "pid",
    "rule": "robust_mpc",
}
# (collision episodes, mean efficiency return) per method, paper-like
BASE = {
    "safe_rmm": (0, 3.2),
    "safe_mm": (0, 3.1),
    "mcp": (2, 1.3),
    "mp": (7, 2.9),
    "rule": (1, 2.4),
}


def make_cell(
    scenario: str,
    noise: str,
    method: str,
    n_collided: int,
    mean_return: float,
    episodes: int = 10,
    train_seed: int | None = None,
    seed: int = 0,
) -> dict:
    """A result cell of ``episodes`` records with ``n_collided`` collisions, mean return exact."""
    rng = np.random.default_rng(seed)
    noise_ = rng.normal(0.0, 0.2, episodes)
    returns = mean_return + noise_ - noise_.mean()
    records = []
    for k in range(episodes):
        hit = k < n_collided
        records.append(
            EpisodeRecord(
                seed=1000 + k,
                collision_events=int(hit),
                collided=hit,
                efficiency_return=float(returns[k]),
                total_return=float(returns[k]) - 5.0 * hit,
                success=0.0 if hit else 1.0,
                fallback_rate=0.01 * (k % 3),
                min_true_barrier=float(-0.5 if hit else 0.2 + 0.1 * k),
                steps=50,
                sim_time=8.0 + 0.2 * k,
            )
        )
    labels = {
        "scenario": scenario,
        "noise": noise,
        "method": method,
        "policy": method,
        "controller": CONTROLLERS[method],
        "backend": "builtin",
    }
    if train_seed is not None:
        labels["train_seed"] = train_seed
    return summarise(records, **labels)


def write_log(run_dir, episodes: int, slope: float, seed: int) -> None:
    """A training run folder with a ``log.jsonl`` of rising efficiency returns."""
    run_dir.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    with open(run_dir / "log.jsonl", "w") as fh:
        for ep in range(episodes):
            eff = slope * ep + rng.normal(0, 0.3)
            fh.write(
                json.dumps(
                    {
                        "episode": ep,
                        "seed": ep,
                        "return": eff - 1.0,
                        "efficiency_return": eff,
                        "collisions": int(rng.random() < 0.1),
                    }
                )
                + "\n"
            )
