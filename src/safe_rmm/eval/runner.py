"""Evaluate scripted policies under a named controller, and write ``results.json``."""

from __future__ import annotations

import json
from pathlib import Path

from safe_rmm.baselines.scripted import SCRIPTED
from safe_rmm.control.registry import make_controller
from safe_rmm.env.cav_env import CavEnv
from safe_rmm.eval.evaluate import episode_seeds, evaluate_cell
from safe_rmm.provenance import versions


def evaluate_scripted(cfg, noises: list[str], policy: str, controller: str, episodes: int,
                      seed: int, progress: bool = True, barrier_probe=None) -> list[dict]:
    """One cell per noise model; the same episode seeds for every noise and controller."""
    seeds = episode_seeds(seed, episodes)
    cells = []
    for noise in noises:
        def make(noise=noise):
            return CavEnv(cfg, noise=noise, controller=make_controller(controller, cfg))

        labels = {"scenario": cfg.scenario.name, "noise": noise, "policy": policy,
                  "controller": controller, "backend": "builtin"}
        cells.append(evaluate_cell(make, SCRIPTED[policy](), seeds, labels, barrier_probe,
                                   progress))
    return cells


def write_results(out_dir, cells: list[dict], cfg) -> Path:
    """Write ``out_dir/results.json`` with the cells, the resolved config and the versions."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "results.json"
    payload = {"cells": cells, "config": cfg.model_dump(mode="json"), "versions": versions()}
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(payload, indent=1))
    tmp.replace(path)
    return path
