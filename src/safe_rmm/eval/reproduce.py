"""``safe-rmm reproduce``: the paper's Table I in one command (SPEC 8).

Trains every learned method on every scenario (noise-free, ``seeds`` training seeds), then
evaluates all five methods under the paper's four noise models (``Plan.noises``; more columns,
e.g. the adversaries ``adv_ctrl`` and ``adv_policy``, with ``--add-noise``) on the same episode
seeds, and writes the tables, figures and rendered episodes. Everything lands under ``out``:

    runs/<scenario>/<method>/seed<k>/      training runs (resumable, see marl/run.py)
    cells/<scenario>/<method>[_seed<k>].json  evaluated cells of one (method, training seed)
    cells/<scenario>/<method>[_seed<k>]__<noise>.json  an added column's cell (--add-noise)
    results.json, table*.{md,csv,tex} (table_pairs: paired differences), figures/, episodes/,
    timing.json, reproduce.json

Each finished piece is kept, so an interrupted ``reproduce`` continues where it stopped: a
training run resumes from its last good checkpoint, and the evaluations of each scenario that
finished are read back.
A cell file records the fingerprint of what produced it (run, config, budget) and is redone
when that changes.
"""

from __future__ import annotations

import hashlib
import json
import signal
import time
from dataclasses import dataclass
from itertools import product
from pathlib import Path

from tqdm import tqdm

from safe_rmm.errors import Interrupted
from safe_rmm.eval.evaluate import NOISE_MODELS
from safe_rmm.eval.policies import PolicySpec
from safe_rmm.eval.runner import Job, run_jobs, write_results
from safe_rmm.eval.training import (
    CELL_LATER,
    fingerprint,
    load_run,
    method_config,
    train,
    without_later,
)
from safe_rmm.methods import get_method
from safe_rmm.parallel import Processes, stop_workers
from safe_rmm.settings import PAPER_SCENARIOS, load_config
from safe_rmm.stop import StopSignals

METHOD_ORDER = ("safe_rmm", "safe_mm", "mcp", "mp", "rule")


@dataclass(frozen=True)
class Budget:
    """How much to train and evaluate: episodes per training run, evaluation episodes per cell,
    number of training seeds."""

    train_episodes: int
    eval_episodes: int
    seeds: int = 1


PAPER = Budget(train_episodes=200, eval_episodes=50)
QUICK = Budget(train_episodes=16, eval_episodes=10)


@dataclass
class Plan:
    """One ``reproduce`` invocation (see :func:`reproduce`)."""

    out: Path
    budget: Budget
    scenarios: tuple[str, ...] = PAPER_SCENARIOS
    methods: tuple[str, ...] = METHOD_ORDER
    workers: int = 2
    ray: str | None = None
    eval_seed: int = 0
    config_file: str | None = None
    sets: tuple[str, ...] = ()
    progress: bool = True
    gifs: bool = True
    noises: tuple[str, ...] = NOISE_MODELS

    def method_noises(self, method: str) -> tuple[str, ...]:
        """The noise columns of ``method``: ``adv_policy`` attacks a policy's action
        distribution, which the rule-based policy does not have (its cell is left out)."""
        if get_method(method).learned:
            return self.noises
        return tuple(n for n in self.noises if n != "adv_policy")


class Timer:
    """Wall-clock seconds: per phase (``wall``: train, evaluate, outputs; they add up to the
    command's time) and per piece of work (``parts``: one training run, one scenario's
    evaluation; runs in parallel overlap). Saved to ``timing.json`` after each addition and
    accumulated over resumed invocations."""

    def __init__(self, path: Path) -> None:
        self.path = path
        saved = json.loads(path.read_text()) if path.exists() else {}
        self.wall: dict[str, float] = saved.get("wall", {})
        self.parts: dict[str, float] = saved.get("parts", {})

    def add(self, name: str, seconds: float) -> None:
        self.parts[name] = self.parts.get(name, 0.0) + seconds
        self._save()

    def phase(self, name: str, seconds: float) -> None:
        self.wall[name] = self.wall.get(name, 0.0) + seconds
        self._save()

    @property
    def total(self) -> float:
        return sum(self.wall.values())

    def _save(self) -> None:
        self.path.write_text(
            json.dumps({"wall": self.wall, "total_s": self.total, "parts": self.parts}, indent=1)
        )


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


def _targets(plan: Plan, scenario: str, method: str, runs: dict):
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


def _cell_key(plan: Plan, cfg, labels: dict, noises: tuple[str, ...] = NOISE_MODELS) -> str:
    extra = {} if noises == NOISE_MODELS else {"noises": list(noises)}  # old keys stay valid
    blob = json.dumps(
        {
            **extra,
            "labels": labels,
            # the robustness section is in its consumers' fields (cells keep their keys)
            "config": without_later(
                cfg.model_dump(mode="json", exclude={"robustness"}), CELL_LATER
            ),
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
                _targets(plan, scenario, method, runs), _cell_groups(plan.method_noises(method))
            ):
                path = plan.out / "cells" / scenario / f"{name}{suffix}.json"
                key = _cell_key(plan, cfg, labels, noises)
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
            tmp = path.with_suffix(".tmp")
            tmp.write_text(json.dumps({"key": key, "cells": job_cells}))
            tmp.replace(path)
            cells += job_cells
    return cells


def reproduce(plan: Plan) -> dict:
    """Train, evaluate and write every output of ``plan``; returns a summary dict with the
    output paths and the time spent per phase.

    SIGINT or SIGTERM (to this process, or to its whole group) stop it: the signal goes on to
    the worker processes, whose training runs stop at their next safe point with a checkpoint;
    finished runs and cells are kept, and :class:`~safe_rmm.errors.Interrupted` says that the
    same command continues.
    """
    with StopSignals(
        "stopping: training runs checkpoint at their next safe point", stop_workers
    ) as stop:
        try:
            return _phases(plan)
        except Exception as exc:
            if not stop.signum and not isinstance(exc, Interrupted):
                raise
            signum = stop.signum or getattr(exc, "signum", signal.SIGINT)
            raise Interrupted(
                f"{signal.Signals(signum).name}: stopped; finished training runs and evaluated "
                f"cells are kept in {plan.out}, an unfinished run resumes from its last "
                "checkpoint. Continue with the same command (safe-rmm reproduce --out "
                f"{plan.out} and the same options).",
                int(signum),
            ) from exc


def _phases(plan: Plan) -> dict:
    plan.out.mkdir(parents=True, exist_ok=True)
    _write_manifest(plan)
    timer = Timer(plan.out / "timing.json")
    t0 = time.perf_counter()
    runs = train_all(plan, timer)
    t1 = time.perf_counter()
    timer.phase("train", t1 - t0)
    cells = evaluate_all(plan, runs, timer)
    t2 = time.perf_counter()
    timer.phase("evaluate", t2 - t1)
    cfg = load_config(plan.scenarios[0], plan.config_file, plan.sets)
    results = write_results(plan.out, cells, cfg)
    written = write_outputs(plan, cells, runs)
    timer.phase("outputs", time.perf_counter() - t2)
    return {"results": results, "outputs": written, "timing": timer}


def _write_manifest(plan: Plan) -> None:
    """``reproduce.json``: the budget, selection, overrides, versions and git commit."""
    from dataclasses import asdict

    from safe_rmm.provenance import git_commit, versions

    record = {
        "budget": asdict(plan.budget),
        "scenarios": list(plan.scenarios),
        "methods": list(plan.methods),
        "noises": list(plan.noises),
        "eval_seed": plan.eval_seed,
        "config_file": plan.config_file,
        "sets": list(plan.sets),
        "ray": plan.ray,
        "workers": plan.workers,
        "versions": versions(),
        "git_commit": git_commit(),
    }
    (plan.out / "reproduce.json").write_text(json.dumps(record, indent=1))


def write_outputs(plan: Plan, cells: list[dict], runs: dict) -> list[Path]:
    """Tables, figures and (optionally) one rendered conflict episode per method/scenario."""
    from safe_rmm.eval.figures import noise_comparison, training_figures
    from safe_rmm.eval.table_pairs import write_pairs
    from safe_rmm.eval.tables import write_tables

    written = list(write_tables(cells, plan.out)) + write_pairs(cells, plan.out)
    fig = plan.out / "figures"
    written += training_figures(runs, fig)
    written.append(noise_comparison(cells, fig / "noise_comparison.png"))
    if plan.gifs:
        written += render_episodes(plan, runs)
    return written


def render_episodes(plan: Plan, runs: dict, noise: str = "err_v") -> list[Path]:
    """``episodes/<method>_<scenario>.gif``: per scenario, one conflict episode (the seed where
    full-throttle CAVs that ignore everyone collide; :mod:`safe_rmm.eval.episodes`) played by
    every method, under ``noise``."""
    from safe_rmm.eval.episodes import conflict_episode, pick_conflict_seed
    from safe_rmm.eval.evaluate import episode_seeds

    out = []
    seeds = episode_seeds(plan.eval_seed, plan.budget.eval_episodes)
    for scenario in plan.scenarios:
        todo = [
            m for m in plan.methods if not (plan.out / "episodes" / f"{m}_{scenario}.gif").exists()
        ]
        out += [
            plan.out / "episodes" / f"{m}_{scenario}.gif" for m in plan.methods if m not in todo
        ]
        if not todo:
            continue
        seed = pick_conflict_seed(
            load_config(scenario, plan.config_file, plan.sets), noise, seeds
        ).seed
        for method in todo:
            _, cfg, policy, _ = next(_targets(plan, scenario, method, runs))
            path = plan.out / "episodes" / f"{method}_{scenario}.gif"
            controller = get_method(method).controller
            got = conflict_episode(
                cfg,
                policy,
                controller,
                [seed],
                path,
                noise=noise,
                label=f"{method} over {controller}",
            )
            out.append(got.path)
    return out
