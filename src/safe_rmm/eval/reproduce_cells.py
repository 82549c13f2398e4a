"""``reproduce``'s cells phase: every method x scenario x noise cell evaluated on the same
episode seeds, one file per (method, training seed) (``cells/<scenario>/<name>.json``) and per
added column (``<name>__<noise>.json``), keyed on what produced it (run, config, budget), read
back while its key holds and redone when it changes."""

from __future__ import annotations

import hashlib
import json
import time
from itertools import product
from pathlib import Path

from safe_rmm.eval.evaluate import NOISE_MODELS
from safe_rmm.eval.policies import PolicySpec
from safe_rmm.eval.reproduce_plan import Plan, Timer
from safe_rmm.eval.runner import Job, run_jobs
from safe_rmm.eval.training import CELL_LATER, fingerprint, hashed, load_run
from safe_rmm.files import write_json
from safe_rmm.methods import get_method
from safe_rmm.settings import load_config


def targets(plan: Plan, scenario: str, method: str, runs: dict):
    """(name, config, policy, labels) of each evaluation of ``method`` on ``scenario``."""
    m = get_method(method)
    if not m.learned:
        cfg = load_config(scenario, plan.config_file, plan.sets)
        yield method, cfg, PolicySpec("rule", rule=cfg.rule), {"policy": "rule", "method": method}
        return
    for seed, folder in enumerate(runs[scenario][method]):
        _, run_cfg, policy = load_run(folder)
        cfg = load_config(
            scenario, plan.config_file, plan.sets, base=run_cfg.model_dump(mode="json")
        )
        labels = {
            "policy": "learned",
            "method": method,
            "train_seed": seed,
            "run": str(folder),
            "checkpoint": policy.checkpoint,
        }
        yield f"{method}_seed{seed}", cfg, PolicySpec("learned", run=str(folder)), labels


def _cell_groups(noises: tuple[str, ...]) -> list[tuple[str, tuple[str, ...]]]:
    """The cell files of one (method, training seed): (file suffix, noises). The paper's
    columns share one file (its key as before any column was added); each added column has
    its own (``__<noise>``), so adding or dropping one evaluates nothing else again."""
    paper = tuple(n for n in noises if n in NOISE_MODELS)
    groups = [("", paper)] if paper else []
    return groups + [(f"__{n}", (n,)) for n in noises if n not in NOISE_MODELS]


def cell_key(plan: Plan, cfg, labels: dict, noises: tuple[str, ...] = NOISE_MODELS) -> str:
    extra = {} if noises == NOISE_MODELS else {"noises": list(noises)}  # old keys stay valid
    blob = json.dumps(
        {
            **extra,
            "labels": labels,
            # the robustness section is in its consumers' fields (cells keep their keys)
            "config": hashed(cfg.model_dump(mode="json", exclude={"robustness"}), CELL_LATER),
            "episodes": plan.budget.eval_episodes,
            "seed": plan.eval_seed,
            "run": _run_identity(labels.get("run")),
        },
        sort_keys=True,
    )
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def _run_identity(folder: str | None) -> str | None:
    """The run's fingerprint, newest and best checkpoints, so retraining invalidates its
    cells."""
    if folder is None:
        return None
    record = json.loads((Path(folder) / "config.json").read_text())
    ck = Path(folder) / "checkpoints"
    newest = sorted(p.name for p in ck.glob("ckpt_*.json"))[-1:]
    if (ck / "best.json").exists():
        newest.append(json.loads((ck / "best.json").read_text()).get("sha256"))
    from safe_rmm.config import validate
    from safe_rmm.eval.run_folder import upgraded
    from safe_rmm.settings import Config

    cfg = validate(Config, upgraded(record["config"]))
    return f"{fingerprint(record['method'], record['seed'], cfg)}:{newest}"


def evaluate_all(plan: Plan, runs: dict, timer: Timer) -> list[dict]:
    """Every method x scenario x noise cell, reading back the ones already done; the rest of a
    scenario's evaluations share one process pool (or Ray)."""
    cells: list[dict] = []
    for scenario in plan.scenarios:
        pending: list[tuple[Path, str, Job]] = []
        for method in plan.methods:
            for (name, cfg, policy, labels), (suffix, noises) in product(
                targets(plan, scenario, method, runs), _cell_groups(plan.method_noises(method))
            ):
                path = plan.out / "cells" / scenario / f"{name}{suffix}.json"
                key = cell_key(plan, cfg, labels, noises)
                saved = json.loads(path.read_text()) if path.exists() else {}
                if saved.get("key") == key:
                    cells += saved["cells"]
                    continue
                pending.append(
                    (
                        path,
                        key,
                        Job(
                            cfg,
                            noises,
                            policy,
                            get_method(method).controller,
                            plan.budget.eval_episodes,
                            plan.eval_seed,
                            labels,
                        ),
                    )
                )
        if not pending:
            continue
        t0 = time.perf_counter()
        got = run_jobs(
            [job for *_, job in pending],
            plan.workers,
            plan.progress,
            plan.ray,
            desc=f"evaluate {scenario}",
        )
        timer.add(f"evaluate/{scenario}", time.perf_counter() - t0)
        for (path, key, _), job_cells in zip(pending, got, strict=True):
            path.parent.mkdir(parents=True, exist_ok=True)
            write_json(path, {"key": key, "cells": job_cells}, indent=None)
            cells += job_cells
    return cells
