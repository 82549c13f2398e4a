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

This module runs the phases in order and writes the outputs; the plan and timer are in
:mod:`.reproduce_plan`, the training phase in :mod:`.reproduce_train` and the cells phase in
:mod:`.reproduce_cells`.
"""

from __future__ import annotations

import signal
import time
from pathlib import Path

from safe_rmm.errors import Interrupted
from safe_rmm.eval.reproduce_cells import evaluate_all, targets
from safe_rmm.eval.reproduce_plan import Plan, Timer
from safe_rmm.eval.reproduce_train import train_all
from safe_rmm.eval.runner import write_results
from safe_rmm.files import write_json
from safe_rmm.methods import get_method
from safe_rmm.parallel import stop_workers
from safe_rmm.settings import load_config
from safe_rmm.stop import StopSignals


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
    write_json(plan.out / "reproduce.json", record)


def write_outputs(plan: Plan, cells: list[dict], runs: dict) -> list[Path]:
    """Tables, figures and (optionally) one rendered conflict episode per method/scenario."""
    from safe_rmm.eval.noise_figure import noise_comparison
    from safe_rmm.eval.table_pairs import write_pairs
    from safe_rmm.eval.tables import write_tables
    from safe_rmm.eval.training_curves import training_figures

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
            _, cfg, policy, _ = next(targets(plan, scenario, method, runs))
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
