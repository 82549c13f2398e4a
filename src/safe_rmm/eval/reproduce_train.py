"""``reproduce``'s training phase: every learned method on every scenario, noise-free, one run
folder per training seed (``runs/<scenario>/<method>/seed<k>/``), resumed from its last good
checkpoint and skipped when finished; the runs go in parallel locally, or one after the other
on Ray."""

from __future__ import annotations

import time
from pathlib import Path

from tqdm import tqdm

from safe_rmm.eval.reproduce_plan import Plan, Timer
from safe_rmm.eval.training import method_config, train
from safe_rmm.methods import get_method
from safe_rmm.parallel import Processes


def run_dir(plan: Plan, scenario: str, method: str, seed: int) -> Path:
    return plan.out / "runs" / scenario / method / f"seed{seed}"


def _train_sets(plan: Plan, workers: int) -> list[str]:
    sets = list(plan.sets) + [
        f"train.episodes={plan.budget.train_episodes}",
        f"train.workers={workers}",
    ]
    if plan.ray:
        sets.append(f"train.ray_address={plan.ray}")
    return sets


def _finished(folder: Path, episodes: int) -> bool:
    log = folder / "log.jsonl"
    return (
        log.exists()
        and sum(1 for _ in log.open()) >= episodes
        and any((folder / "checkpoints").glob("*.json"))
    )


def _train_one(
    plan: Plan, scenario: str, method: str, seed: int, workers: int, progress: bool
) -> tuple[str, float]:
    """Train (resuming) one run; returns its timing key and wall seconds."""
    import torch

    torch.set_num_threads(1)
    folder = run_dir(plan, scenario, method, seed)
    cfg = method_config(method, scenario, plan.config_file, _train_sets(plan, workers))
    t0 = time.perf_counter()
    train(method, cfg, seed, folder, resume=True, progress=progress)
    return f"train/{scenario}/{method}", time.perf_counter() - t0


def train_all(plan: Plan, timer: Timer) -> dict[str, dict[str, list[Path]]]:
    """Train (or resume, or skip when finished) every learned method; scenario -> method ->
    run folders, one per training seed.

    Locally the runs themselves go in parallel, ``plan.workers`` at a time, each with in-process
    rollouts (no per-run worker start-up; results do not depend on the executor). On Ray, runs
    go one after the other, each spreading its rollouts over the cluster.
    """
    runs: dict[str, dict[str, list[Path]]] = {}
    todo = []
    for scenario in plan.scenarios:
        for method in plan.methods:
            if not get_method(method).learned:
                continue
            for seed in range(plan.budget.seeds):
                folder = run_dir(plan, scenario, method, seed)
                runs.setdefault(scenario, {}).setdefault(method, []).append(folder)
                if not _finished(folder, plan.budget.train_episodes):
                    todo.append((scenario, method, seed))
    if plan.ray or plan.workers <= 1 or len(todo) <= 1:
        for job in todo:
            print(f"train {job[1]} on {job[0]}, seed {job[2]}", flush=True)
            timer.add(*_train_one(plan, *job, plan.workers, plan.progress))
        return runs
    bar = tqdm(total=len(todo), desc="train runs", disable=not plan.progress)
    pool = Processes(plan.workers)
    try:
        for key, seconds in pool.map(_train_task, todo, (plan,), bar.update):
            timer.add(key, seconds)
    finally:
        pool.close()
        bar.close()
    return runs


def _train_task(state: dict, plan: Plan, scenario: str, method: str, seed: int):
    """One training run in a worker process (in-process rollouts, no progress bar)."""
    return _train_one(plan, scenario, method, seed, 1, False)
