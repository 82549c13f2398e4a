"""Ablation of the learner's settings on one scenario (issue 17, item 2): does a variant keep the
greedy policy from drifting below ``keep_lane_max``?

Each variant (a name and ``--set``-style overrides of the run config) trains ``--episodes``
episodes per training seed with the project's trainer (no validation: the last policy is
scored), then its greedy policy plays ``--eval-episodes`` unseen evaluation episodes
(:func:`~safe_rmm.eval.evaluate.episode_seeds` of ``--eval-seed``, neither training nor
validation episodes) over the method's controller, noise-free, paired with the scripted
``keep_lane_max`` (and each ``--reference`` scripted policy) on the same episodes. ``--set``
applies to every run and every policy (e.g. ``planner.action_set=coordinated``). Per variant: the
paired difference of the discounted efficiency return to ``keep_lane_max`` (and to each
reference) with its 95 % t-interval, per training seed and pooled
(each episode's difference averaged over the seeds, the interval over episodes: it does not
cover the spread between training seeds), and the learner's diagnostics from the runs'
``log.jsonl`` (final explained variance, mean approximate KL per update, final entropy, KL to
the initial policy and the share of visited states where the greedy action is still the
initial one).

    nice -n 10 .venv/bin/python bench/ablation.py --out /tmp/abl --episodes 40 --seeds 0 1 \\
        --set planner.action_set=coordinated --reference first_come --variant default \\
        --variant "mappo:train.lr_actor=5e-4,train.episodes_per_update=8" \\
        --json results/bench/ablation.json

Finished runs and evaluations are kept in ``--out`` and read back when the command is repeated
with the same ``--scenario``, ``--method``, ``--episodes``, ``--set`` and evaluation episodes
(recorded in ``--out``/``settings.json``; other ones are refused: use another folder).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from safe_rmm.eval.policies import PolicySpec
from safe_rmm.eval.runner import Job, run_jobs
from safe_rmm.eval.training import method_config, train
from safe_rmm.methods import get_method

sys.path.insert(0, str(Path(__file__).resolve().parent))
from ab import load_text  # noqa: E402
from headroom import paired  # noqa: E402

DIAGNOSTICS = ("explained_variance", "approx_kl", "entropy", "kl_to_init", "greedy_as_init")


def check_out(args) -> None:
    """Record the settings that ``--out``'s cached runs and cells depend on; refuse other ones."""
    keep = ("scenario", "method", "episodes", "set", "eval_episodes", "eval_seed")
    settings = {k: getattr(args, k) for k in keep}
    path = Path(args.out) / "settings.json"
    if path.exists():
        saved = json.loads(path.read_text())
        if saved != settings:
            differ = sorted(k for k in keep if saved.get(k) != settings[k])
            sys.exit(
                f"{args.out} holds runs made with other {', '.join(differ)}: use another --out"
            )
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(settings, indent=1))


def parse_variant(text: str) -> tuple[str, list[str]]:
    """``name`` or ``name:key=value,key=value`` -> (name, [key=value, ...])."""
    name, _, sets = text.partition(":")
    return name, [s for s in sets.split(",") if s]


def train_variant(args, name: str, sets: list[str], seed: int) -> Path:
    """Train (or find finished) one run of a variant; returns its folder, where ``cost.json``
    keeps the run's wall and CPU seconds (one process: its CPU time is the run's work)."""
    folder = Path(args.out) / "runs" / name / f"seed{seed}"
    cost = folder / "cost.json"
    if cost.exists():
        return folder
    base = [
        f"train.episodes={args.episodes}",
        "train.workers=1",
        "train.validate_every=0",
        f"train.checkpoint_every={args.episodes}",
    ]
    cfg = method_config(args.method, args.scenario, sets=[*args.set, *base, *sets])
    t0, c0 = time.perf_counter(), time.process_time()
    train(args.method, cfg, seed, folder, resume=True, progress=False)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    cost.write_text(json.dumps({"wall_s": wall, "cpu_s": cpu, "episodes": args.episodes}))
    return folder


def evaluate(args, key: str, policy: PolicySpec, sets: list[str]) -> np.ndarray:
    """(E,) efficiency returns of ``policy`` on the evaluation episodes (cached under key)."""
    path = Path(args.out) / "cells" / f"{key}.json"
    if path.exists():
        return np.array(json.loads(path.read_text()))
    cfg = method_config(args.method, args.scenario, sets=[*args.set, *sets])
    job = Job(
        cfg,
        ("none",),
        policy,
        get_method(args.method).controller,
        args.eval_episodes,
        args.eval_seed,
        {"policy": key},
    )
    cell = run_jobs([job], 1, progress=False, desc=key)[0][0]
    returns = [r["efficiency_return"] for r in cell["records"]]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(returns))
    return np.array(returns)


def diagnostics(folder: Path) -> dict:
    """Per-update diagnostics of a run: the last update's and the mean over updates."""
    rows = [json.loads(x) for x in (folder / "log.jsonl").read_text().splitlines()]
    config = json.loads((folder / "config.json").read_text())["config"]
    per_update = rows[:: config["train"]["episodes_per_update"]]  # an update's rows share it
    last = rows[-1]
    out = {f"final_{k}": last.get(k, float("nan")) for k in DIAGNOSTICS}
    cost = json.loads((folder / "cost.json").read_text())
    out["train_cpu_per_episode_s"] = cost["cpu_s"] / cost["episodes"]
    out["train_wall_per_episode_s"] = cost["wall_s"] / cost["episodes"]
    out["mean_approx_kl"] = float(np.mean([r["approx_kl"] for r in per_update]))
    out["mean_clip_frac"] = float(np.mean([r["clip_frac"] for r in per_update]))
    out["mean_explained_variance"] = float(
        np.nanmean([r["explained_variance"] for r in per_update])
    )
    return out


def interval(diff: np.ndarray) -> dict:
    """{"diff", "low", "high"}: the mean of the paired differences (E,) and its 95 % t-interval."""
    return dict(zip(("diff", "low", "high"), paired(diff), strict=True))


def row_of(name: str, diffs: list[np.ndarray], diags: list[dict], seeds) -> dict:
    """A variant's row: ``diffs`` (one (E,) array per training seed) are its returns minus
    keep_lane_max's on the same episodes."""
    pooled = np.mean(diffs, axis=0)
    m, lo, hi = paired(pooled)
    per_seed = [interval(d) for d in diffs]
    mean_diag = {k: float(np.nanmean([d[k] for d in diags])) for k in diags[0]}
    return {
        "variant": name,
        "seeds": list(seeds),
        "diff": m,
        "low": lo,
        "high": hi,
        "per_seed": per_seed,
        **mean_diag,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, help="folder for the runs and cached evaluations")
    ap.add_argument("--scenario", default="intersection")
    ap.add_argument("--method", default="safe_mm")
    ap.add_argument("--episodes", type=int, default=40, help="training episodes per run")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--eval-episodes", type=int, default=20)
    ap.add_argument("--eval-seed", type=int, default=0)
    ap.add_argument("--variant", action="append", help="name[:key=value,...] (repeatable)")
    ap.add_argument(
        "--set", action="append", default=[], help="key=value for every run and policy (repeatable)"
    )
    ap.add_argument(
        "--reference",
        action="append",
        default=[],
        help="a scripted policy to score beside keep_lane_max, e.g. first_come (repeatable)",
    )
    ap.add_argument("--json", help="write the table here")
    args = ap.parse_args()
    variants = [parse_variant(v) for v in args.variant or ["default"]]
    check_out(args)
    c0 = time.process_time()
    base = evaluate(args, "keep_lane_max", PolicySpec("scripted", "keep_lane_max"), [])
    eval_cpu = (time.process_time() - c0) / len(base)  # ~0 when read back from --out
    print(
        f"keep_lane_max: {base.mean():.3f} on {len(base)} episodes, CPU {eval_cpu:.2f} s per "
        f"episode ({load_text()})"
    )
    references = {
        ref: evaluate(args, ref, PolicySpec("scripted", ref), []) - base for ref in args.reference
    }
    for ref, diff in references.items():
        r = interval(diff)
        print(f"{ref} - keep_lane_max: {r['diff']:+.3f} [{r['low']:+.3f}, {r['high']:+.3f}]")
    rows = []
    for name, sets in variants:
        diffs, diags = [], []
        for seed in args.seeds:
            folder = train_variant(args, name, sets, seed)
            spec = PolicySpec("learned", run=str(folder), checkpoint="last")
            diffs.append(evaluate(args, f"{name}_seed{seed}", spec, sets) - base)
            diags.append(diagnostics(folder))
        row = row_of(name, diffs, diags, args.seeds)
        row["sets"] = sets
        row["vs_reference"] = {
            ref: interval(np.mean(diffs, axis=0) - diff) for ref, diff in references.items()
        }
        rows.append(row)
        print(
            f"{name:>24}: {row['diff']:+.3f} [{row['low']:+.3f}, {row['high']:+.3f}]  "
            f"EV {row['final_explained_variance']:.2f}  KL {row['mean_approx_kl']:.4f}  "
            f"H {row['final_entropy']:.2f}  KL0 {row['final_kl_to_init']:.3f}  "
            f"greedy=init {row['final_greedy_as_init']:.2f}  "
            f"CPU {row['train_cpu_per_episode_s']:.1f} s/episode  ({load_text()})",
            flush=True,
        )
        for ref, r in row["vs_reference"].items():
            print(f"{'- ' + ref:>26}: {r['diff']:+.3f} [{r['low']:+.3f}, {r['high']:+.3f}]")
    if args.json:
        record = {
            "scenario": args.scenario,
            "method": args.method,
            "episodes": args.episodes,
            "eval_episodes": args.eval_episodes,
            "eval_seed": args.eval_seed,
            "sets": args.set,
            "keep_lane_max_mean": float(base.mean()),
            "reference_minus_keep_lane_max": {
                ref: interval(diff) for ref, diff in references.items()
            },
            "keep_lane_max_cpu_per_episode_s": eval_cpu,
            "rows": rows,
            "load": load_text(),
        }
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(record, indent=1))


if __name__ == "__main__":
    main()
