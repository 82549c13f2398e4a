"""Training speed per method: environment steps per second, updates per second, the projected
time of the paper's 200 episodes and where it goes (start-up, rollouts of the environment and
its controller, learner updates, validation), measured with the real trainer in one run.

    .venv/bin/python bench/train.py --episodes 8 --json results/bench/train.json

Each method trains ``--episodes`` episodes on each scenario with the default workers; the time
of the first update batch (process start-up, numba/torch warm-up) is reported separately and
excluded from the rates. The run validates twice, before its first update and at its end; the
projection adds the default number of validations (``train.validate_every``,
``train.validate_episodes``) at that speed.
"""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
import time
from pathlib import Path

from safe_rmm.eval.training import method_config, train
from safe_rmm.marl.config import TrainConfig
from safe_rmm.methods import LEARNED
from safe_rmm.provenance import versions


def measure(
    method: str,
    scenario: str,
    episodes: int,
    workers: int,
    validate_episodes: int | None = None,
    episode_time: float | None = None,
    extra_sets: tuple[str, ...] = (),
) -> dict:
    """Train ``episodes`` episodes of ``method`` on ``scenario`` and time it."""
    from safe_rmm.marl import run, trainer

    sets = [
        f"train.episodes={episodes}",
        f"train.workers={workers}",
        f"train.checkpoint_every={episodes}",
        f"train.validate_every={episodes}",
    ]
    if validate_episodes is not None:
        sets.append(f"train.validate_episodes={validate_episodes}")
    if episode_time is not None:
        sets.append(f"scenario.episode_time={episode_time}")
    cfg = method_config(method, scenario, sets=[*sets, *extra_sets])
    per_update = cfg.train.episodes_per_update
    marks: list[tuple[float, float]] = []  # (time before update, update seconds)
    original = trainer.Learner.update
    validate = run.TrainingRun._validate
    val_s: list[float] = []

    cpu: dict[str, list[float]] = {"update": [], "validation": [], "mark": []}

    def timed_validation(self, executor, writer):
        t0, c0 = time.perf_counter(), time.process_time()
        validate(self, executor, writer)
        val_s.append(time.perf_counter() - t0)
        cpu["validation"].append(time.process_time() - c0)

    def timed(self, results, episode):
        t0, c0 = time.perf_counter(), time.process_time()
        out = original(self, results, episode)
        marks.append((t0, time.perf_counter() - t0, sum(r.stats["steps"] for r in results)))
        cpu["update"].append(time.process_time() - c0)
        cpu["mark"].append(time.process_time())
        return out

    trainer.Learner.update = timed
    run.TrainingRun._validate = timed_validation
    try:
        with tempfile.TemporaryDirectory() as tmp:
            start = time.perf_counter()
            train(method, cfg, 0, Path(tmp) / "run", progress=False)
            total = time.perf_counter() - start
    finally:
        trainer.Learner.update = original
        run.TrainingRun._validate = validate
    warm = marks[0][0] + marks[0][1] - start  # start-up + first batch + first update
    rest = marks[1:]
    wall = marks[-1][0] + marks[-1][1] - (marks[0][0] + marks[0][1]) if rest else float("nan")
    steps = sum(m[2] for m in rest)
    upd = sum(m[1] for m in rest)
    eps_per_s = len(rest) * per_update / wall if rest else float("nan")
    default = TrainConfig()  # the defaults, not this run's validations
    every = default.validate_every
    validations = 1 + -(-200 // every) if every else 0  # the initial policy's, then every
    per_episode = sum(val_s) / max(len(val_s), 1) / cfg.train.validate_episodes
    val_total = validations * default.validate_episodes * per_episode
    loop = (200 - per_update) / eps_per_s  # rollouts and updates after the first batch
    parts = {  # where a default 200-episode run's time goes [s]
        "startup": warm,
        "rollouts": loop * (1 - upd / wall),
        "learner": loop * upd / wall,
        "validation": val_total,
    }
    cpu_parts = {}
    if workers == 1 and len(rest) > 1:  # everything in this process: its CPU time is the work
        loop_cpu = cpu["mark"][-1] - cpu["mark"][0] - sum(cpu["validation"][1:-1])
        learn = sum(cpu["update"][1:]) / len(rest)
        cpu_parts = {
            "cpu_learner_per_update_s": learn,
            "cpu_rollout_per_episode_s": (loop_cpu - learn * len(rest)) / (len(rest) * per_update),
            "cpu_validation_per_episode_s": sum(cpu["validation"])
            / (len(cpu["validation"]) * cfg.train.validate_episodes),
        }
    return {
        **cpu_parts,
        "method": method,
        "scenario": scenario,
        "episodes": episodes,
        "workers": workers,
        "startup_s": warm,
        "total_s": total,
        "agent_steps_per_s": steps / wall,
        "updates_per_s": len(rest) / upd if upd else float("nan"),
        "update_share": upd / wall,
        "episodes_per_s": eps_per_s,
        "validation_s": sum(val_s),
        "projected_validation_200_s": val_total,
        "projected_200_episodes_s": sum(parts.values()),
        "projected_200_parts_s": parts,
    }


def budget_episodes(
    row: dict, budget_s: float, cores: int, per_update: int, every: int, val_eps: int
) -> int:
    """Training episodes that fit ``budget_s`` seconds on ``cores`` idle cores, from a
    one-worker run's CPU times: rollouts and validation episodes spread over the cores, the
    learner's updates one after the other; a validation before the first update and every
    ``every`` episodes (0: none) of ``val_eps`` episodes; start-up not counted."""

    def seconds(n: int) -> float:
        roll = n * row["cpu_rollout_per_episode_s"] / cores
        learn = -(-n // per_update) * row["cpu_learner_per_update_s"]
        validations = (1 + -(-n // every)) if every else 0
        return roll + learn + validations * val_eps * row["cpu_validation_per_episode_s"] / cores

    n = 0
    while seconds(n + per_update) <= budget_s:
        n += per_update
    return n


def _shares(row: dict) -> str:
    """The projected run's parts as shares of its time: start-up, rollouts (environment and
    controller), learner updates, validation."""
    parts, total = row["projected_200_parts_s"], row["projected_200_episodes_s"]
    widths = {"startup": 5, "rollouts": 9, "learner": 9, "validation": 12}
    return "".join(f"{100 * parts[k] / total:>{w - 1}.0f}%" for k, w in widths.items())


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--episodes", type=int, default=8)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--methods", nargs="*", default=list(LEARNED))
    ap.add_argument("--scenarios", nargs="*", default=["intersection", "highway"])
    ap.add_argument("--json", default="results/bench/train.json")
    ap.add_argument(
        "--validate-episodes",
        type=int,
        help="episodes per validation (the projection scales to the default)",
    )
    ap.add_argument(
        "--episode-time",
        type=float,
        help="shorter episodes [s] (smoke tests); default the scenario's",
    )
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        dest="sets",
        help="a config override section.field=value (e.g. mpc.solver=osqp)",
    )
    ap.add_argument(
        "--budget-s",
        type=float,
        default=600.0,
        help="with --workers 1: the training episodes that fit this many seconds on 2 idle "
        "cores, projected from the run's CPU times (default 600)",
    )
    args = ap.parse_args(argv)
    rows = [
        measure(
            m,
            s,
            args.episodes,
            args.workers,
            args.validate_episodes,
            args.episode_time,
            tuple(args.sets),
        )
        for m in args.methods
        for s in args.scenarios
    ]
    head = (
        f"{'method':<10}{'scenario':<14}{'steps/s':>9}{'upd/s':>8}{'upd%':>6}"
        f"{'ep/min':>8}{'200 ep [s]':>12}   start  env+MPC  learner  validation"
    )
    print(head + "\n" + "-" * len(head))
    for r in rows:
        print(
            f"{r['method']:<10}{r['scenario']:<14}{r['agent_steps_per_s']:>9.0f}"
            f"{r['updates_per_s']:>8.2f}{100 * r['update_share']:>6.0f}"
            f"{60 * r['episodes_per_s']:>8.1f}"
            f"{r['projected_200_episodes_s']:>12.0f}   {_shares(r)}"
        )
    for r in rows:
        if "cpu_rollout_per_episode_s" not in r:
            continue
        d = TrainConfig()
        fit = budget_episodes(
            r, args.budget_s, 2, d.episodes_per_update, d.validate_every, d.validate_episodes
        )
        r["budget_episodes"] = {"budget_s": args.budget_s, "cores": 2, "episodes": fit}
        print(
            f"{r['method']} {r['scenario']}: CPU {r['cpu_rollout_per_episode_s']:.2f} s per "
            f"episode, {r['cpu_learner_per_update_s']:.2f} s per update, "
            f"{r['cpu_validation_per_episode_s']:.2f} s per validation episode; "
            f"{fit} episodes fit {args.budget_s:.0f} s on 2 idle cores "
            f"(default validation and update sizes, start-up left out)"
        )
    out = Path(args.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(
        json.dumps(
            {
                "cases": rows,
                "sets": args.sets,
                "target_200_episodes_s": 120,
                "machine": {"platform": platform.platform()},
                "versions": versions(),
            },
            indent=1,
        )
    )
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
