"""Headroom of the crossing order over ``keep_lane_max`` (issue 16, item 3).

Every policy plays the same episode seeds over the robust MPC, per scenario and noise model,
under the coordinated action set (``planner.action_set = coordinated``, ``intent_levels =
n_cavs`` so that the oracle can express any order); ``keep_lane_max`` (every CAV on *go*)
drives exactly as under ``paper``. ``random`` draws among all coordinated actions. On the
highway (no crossings) the policies are ``keep_lane_max``, ``random`` and ``free_lane`` under
``paper``. For each policy: mean efficiency return, collision episodes, and the paired
difference to ``keep_lane_max`` on the same seeds with a 95 % t-interval (absolute and as a
share of ``keep_lane_max``'s mean), and the wall time per episode (the oracle's search
included).

    nice .venv/bin/python bench/headroom.py --episodes 100 --workers 2 --json headroom.json

``--oracle-budget`` caps the oracle's rollouts per episode (``SAFE_RMM_ORACLE_BUDGET``).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

from safe_rmm.eval.policies import PolicySpec
from safe_rmm.eval.runner import Job, run_jobs
from safe_rmm.eval.stats import paired_t as paired
from safe_rmm.settings import load_config

CROSSING = ("keep_lane_max", "random", "first_come", "order_oracle")
HIGHWAY = ("keep_lane_max", "random", "free_lane")


def config(scenario: str, sets: list[str]):
    """The scenario's config under the coordinated set (paper on the highway)."""
    if scenario == "highway":
        return load_config(scenario, sets=sets)
    n = load_config(scenario, sets=sets).scenario.n_cavs
    return load_config(
        scenario,
        sets=["planner.action_set=coordinated", f"planner.intent_levels={max(n, 2)}", *sets],
    )


def measure(
    scenario: str,
    noises: list[str],
    policies: tuple[str, ...],
    episodes: int,
    seed: int,
    workers: int,
    sets: list[str],
    done=None,
) -> list[dict]:
    """Cells of every policy (keep_lane_max first); ``done(rows)`` after each policy."""
    cfg = config(scenario, sets)
    rows = []
    for name in policies:
        job = Job(
            cfg,
            tuple(noises),
            PolicySpec("scripted", name),
            "robust_mpc",
            episodes,
            seed,
            {"policy": name},
        )
        t0 = time.perf_counter()
        cells = run_jobs([job], workers, progress=False, desc=name)[0]
        wall = time.perf_counter() - t0
        for cell in cells:
            cell["seconds_per_episode"] = wall * max(workers, 1) / (episodes * len(noises))
            rows.append(cell)
        print(f"  {scenario} {name}: {wall:.0f} s", flush=True)
        if done is not None:
            done(rows)
    return rows


def compare(rows: list[dict]) -> list[dict]:
    """Paired differences of every cell to keep_lane_max's cell of the same scenario/noise."""
    base = {(r["scenario"], r["noise"]): r for r in rows if r["policy"] == "keep_lane_max"}
    out = []
    for r in rows:
        b = base[(r["scenario"], r["noise"])]
        assert r["episode_seeds"] == b["episode_seeds"]
        diff = np.array([x["efficiency_return"] for x in r["records"]]) - np.array(
            [x["efficiency_return"] for x in b["records"]]
        )
        m, lo, hi = paired(diff)
        ref = b["efficiency_return_mean"]
        out.append(
            {
                k: r[k]
                for k in (
                    "scenario",
                    "noise",
                    "policy",
                    "episodes",
                    "collision_episodes",
                    "collision_episodes_safe_spawn",
                    "unsafe_spawn_episodes",
                    "efficiency_return_mean",
                    "min_true_barrier",
                    "fallback_rate",
                    "success_rate",
                    "seconds_per_episode",
                )
            }
            | {
                "episode_seeds": r["episode_seeds"],  # to pair with another run's cells
                "efficiency_returns": [x["efficiency_return"] for x in r["records"]],
                "diff": m,
                "diff_low": lo,
                "diff_high": hi,
                "share": m / ref,
                "share_low": lo / ref,
                "share_high": hi / ref,
            }
        )
    return out


def table(out: list[dict]) -> str:
    head = (
        f"{'scenario':<19}{'noise':<7}{'policy':<14}{'eps':>4}{'coll/av':>8}{'eff.ret':>9}"
        f"{'diff to KLM [95% CI]':>30}{'share [95% CI]':>24}{'s/ep':>7}"
    )
    lines = [head, "-" * len(head)]
    for r in out:
        coll = f"{r['collision_episodes']}/{r['collision_episodes_safe_spawn']}"
        ci = f"{r['diff']:+.3f} [{r['diff_low']:+.3f}, {r['diff_high']:+.3f}]"
        sh = f"{100 * r['share']:+.1f}% [{100 * r['share_low']:+.1f}, {100 * r['share_high']:+.1f}]"
        lines.append(
            f"{r['scenario']:<19}{r['noise']:<7}{r['policy']:<14}{r['episodes']:>4}"
            f"{coll:>8}{r['efficiency_return_mean']:>9.3f}"
            f"{ci:>30}{sh:>24}{r['seconds_per_episode']:>7.1f}"
        )
    lines.append(
        "coll/av: collision episodes / those from a spawn inside the safe set (avoidable; the "
        "rest were unavoidable at spawn)"
    )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--scenarios", nargs="+", default=["intersection", "intersection_dense"])
    p.add_argument("--noises", nargs="+", default=["none", "err_v"])
    p.add_argument("--policies", nargs="+", default=None, help="default: all of the scenario")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--set", action="append", default=[], help="extra config overrides")
    p.add_argument("--episode-time", type=float, help="scenario.episode_time [s]")
    p.add_argument("--oracle-budget", type=int, default=24, help="oracle rollouts per episode")
    p.add_argument("--json", "--out", dest="out", type=Path, default=Path("headroom.json"))
    args = p.parse_args(argv)
    os.environ["SAFE_RMM_ORACLE_BUDGET"] = str(args.oracle_budget)
    if args.episode_time:
        args.set = [*args.set, f"scenario.episode_time={args.episode_time}"]
    rows: list[dict] = []

    def write(more: list[dict]) -> list[dict]:
        out = compare(rows + more)
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(
            json.dumps({"args": {k: str(v) for k, v in vars(args).items()}, "rows": out}, indent=1)
        )
        return out

    for scen in args.scenarios:
        pols = tuple(args.policies or (HIGHWAY if scen == "highway" else CROSSING))
        if "keep_lane_max" not in pols:
            pols = ("keep_lane_max", *pols)
        rows += measure(
            scen, args.noises, pols, args.episodes, args.seed, args.workers, args.set, write
        )
    print(table(write([])))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
