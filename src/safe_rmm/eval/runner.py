"""Evaluate a high-level policy under a named controller, and write ``results.json``."""

from __future__ import annotations

import json
from pathlib import Path

from safe_rmm.baselines.scripted import SCRIPTED
from safe_rmm.eval.envspec import EnvSpec
from safe_rmm.eval.evaluate import episode_seeds, evaluate_cell
from safe_rmm.provenance import versions


def scripted(name: str):
    """Policy factory of a scripted policy."""
    return lambda env: SCRIPTED[name]()


def rule_policy(env):
    from safe_rmm.baselines.rule import RuleConfig, RulePolicy

    return RulePolicy(env, RuleConfig())


def evaluate(cfg, noises: list[str], policy_fn, controller: str, episodes: int, seed: int,
             labels: dict, progress: bool = True, barrier_probe=None) -> list[dict]:
    """One cell per noise model; the same episode seeds for every noise, policy and controller.

    ``policy_fn(env)`` builds the policy; ``labels`` (policy, method, ...) go into each cell.
    """
    seeds = episode_seeds(seed, episodes)
    if barrier_probe is None:
        barrier_probe = default_probe(cfg)
    cells = []
    for noise in noises:
        cell_labels = {"scenario": cfg.scenario.name, "noise": noise, **labels,
                       "controller": controller, "backend": "builtin"}
        cells.append(evaluate_cell(EnvSpec(cfg, noise, controller), policy_fn, seeds,
                                   cell_labels, barrier_probe, progress))
    return cells


def default_probe(cfg):
    """The true-barrier probe of the control package, when it is available."""
    try:
        from safe_rmm.control.barrier import BarrierConfig, true_min_barrier
    except ImportError:
        return None
    bc = getattr(cfg, "barrier", None) or BarrierConfig()
    return lambda env: true_min_barrier(env.world, bc)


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
