"""Evaluate a high-level policy under a named controller, and write ``results.json``."""

from __future__ import annotations

import json
from pathlib import Path

from safe_rmm.eval.envspec import EnvSpec
from safe_rmm.eval.evaluate import episode_seeds, summarise
from safe_rmm.eval.policies import PolicySpec
from safe_rmm.eval.pool import run_tasks
from safe_rmm.provenance import versions


def evaluate(cfg, noises: list[str], policy: PolicySpec, controller: str, episodes: int,
             seed: int, labels: dict, progress: bool = True, workers: int = 1) -> list[dict]:
    """One cell per noise model; the same episode seeds for every noise, policy and controller.

    ``labels`` (policy, method, ...) go into each cell; episodes run on ``workers`` processes.
    """
    seeds = episode_seeds(seed, episodes)
    tasks = [(EnvSpec(cfg, noise, controller), policy, s) for noise in noises for s in seeds]
    records = run_tasks(tasks, workers, progress, desc=f"{cfg.scenario.name} {controller}")
    cells = []
    for k, noise in enumerate(noises):
        cell_labels = {"scenario": cfg.scenario.name, "noise": noise, **labels,
                       "controller": controller, "backend": cfg.env.backend}
        cells.append(summarise(records[k * episodes : (k + 1) * episodes], **cell_labels))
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
