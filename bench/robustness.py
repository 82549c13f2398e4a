"""The price of robustness (issue 18, item 6): efficiency and collisions against the robust margin.

The robust MPC (``robust_mpc``) with ``keep_lane_max`` plays the same episode seeds for every
robust margin ``robustness.epsilon`` = eps (the same on x, y, vx, vy [m, m/s]) and every noise
model. The noise models keep the paper's magnitudes whatever eps is (``rand`` +-3, ``err_t`` /
``err_v`` up to 5.5, ``adv_ctrl`` +-``noise.adv_bound`` = 5.5): eps below 5.5 guards against
less than the noise can do, eps above it against more. For each (eps, noise): the mean
efficiency return with a 95 % bootstrap interval, collision episodes with the Clopper-Pearson
95 % interval of the rate (all episodes, and those whose spawn lies in the safe set), the
fallback rate and the smallest true barrier. Writes ``DIR/robustness.json`` and
``DIR/robustness.png`` (efficiency and collision rate against eps, one line per noise model).

    nice .venv/bin/python bench/robustness.py --episodes 20 --out results/robustness
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from safe_rmm.eval.policies import PolicySpec
from safe_rmm.eval.runner import Job, run_jobs
from safe_rmm.eval.stats import bootstrap_mean_ci, clopper_pearson
from safe_rmm.settings import load_config

EPSILONS = (0.0, 1.0, 2.0, 3.5, 5.5, 7.0)
NOISES = ("none", "rand", "err_v", "adv_ctrl")


def measure(
    scenario: str,
    epsilons: list[float],
    noises: list[str],
    episodes: int,
    seed: int,
    workers: int,
    sets: list[str],
) -> list[dict]:
    """One row per (eps, noise): the cell's figures and their intervals."""
    rows = []
    for eps in epsilons:
        cfg = load_config(scenario, sets=[*sets, f"robustness.epsilon={eps}"])
        job = Job(
            cfg,
            tuple(noises),
            PolicySpec("scripted", "keep_lane_max"),
            "robust_mpc",
            episodes,
            seed,
            {"policy": "keep_lane_max", "epsilon": eps},
        )
        t0 = time.perf_counter()
        cells = run_jobs([job], workers, progress=False, desc=f"eps={eps}")[0]
        wall = time.perf_counter() - t0
        for cell in cells:
            rows.append(row(cell, eps, wall * max(workers, 1) / (episodes * len(noises))))
        print(f"  eps={eps}: {wall:.0f} s", flush=True)
    return rows


def row(cell: dict, eps: float, seconds: float) -> dict:
    """The figures of one cell, with 95 % intervals."""
    n, k = cell["episodes"], cell["collision_episodes"]
    safe_n = n - cell["unsafe_spawn_episodes"]
    k_safe = cell["collision_episodes_safe_spawn"]
    eff_lo, eff_hi = bootstrap_mean_ci([r["efficiency_return"] for r in cell["records"]])
    rate_lo, rate_hi = clopper_pearson(k, n)
    safe_lo, safe_hi = clopper_pearson(k_safe, safe_n)
    return {
        "scenario": cell["scenario"],
        "noise": cell["noise"],
        "epsilon": eps,
        "episodes": n,
        "efficiency_return_mean": cell["efficiency_return_mean"],
        "efficiency_return_low": eff_lo,
        "efficiency_return_high": eff_hi,
        "collision_episodes": k,
        "collision_rate": k / n if n else float("nan"),
        "collision_rate_low": rate_lo,
        "collision_rate_high": rate_hi,
        "safe_spawn_episodes": safe_n,
        "collision_episodes_safe_spawn": k_safe,
        "collision_rate_safe_spawn_high": safe_hi,
        "collision_rate_safe_spawn_low": safe_lo,
        "fallback_rate": cell["fallback_rate"],
        "success_rate": cell["success_rate"],
        "min_true_barrier": cell["min_true_barrier"],
        "collisions": [
            {"seed": r["seed"], "collisions": r["collisions"]}
            for r in cell["records"]
            if r["collided"]
        ],
        "episode_seeds": cell["episode_seeds"],
        "seconds_per_episode": seconds,
    }


def table(rows: list[dict]) -> str:
    head = (
        f"{'noise':<9}{'eps':>5}{'n':>5}{'eff.ret [95% CI]':>24}{'coll':>6}"
        f"{'rate [95% CI]':>22}{'safe-spawn coll':>17}{'fallbk':>8}{'min b':>8}{'s/ep':>6}"
    )
    lines = [head, "-" * len(head)]
    for r in sorted(rows, key=lambda r: (r["noise"], r["epsilon"])):
        eff = (
            f"{r['efficiency_return_mean']:.3f} "
            f"[{r['efficiency_return_low']:.3f}, {r['efficiency_return_high']:.3f}]"
        )
        rate = (
            f"{r['collision_rate']:.3f} [{r['collision_rate_low']:.3f}, "
            f"{r['collision_rate_high']:.3f}]"
        )
        safe = f"{r['collision_episodes_safe_spawn']}/{r['safe_spawn_episodes']}"
        lines.append(
            f"{r['noise']:<9}{r['epsilon']:>5.1f}{r['episodes']:>5}{eff:>24}"
            f"{r['collision_episodes']:>6}{rate:>22}{safe:>17}{r['fallback_rate']:>8.3f}"
            f"{r['min_true_barrier']:>8.2f}{r['seconds_per_episode']:>6.1f}"
        )
    return "\n".join(lines)


def figure(rows: list[dict], path: Path) -> None:
    """Efficiency return and collision rate against eps (95 % intervals), per noise model."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_e, ax_c) = plt.subplots(1, 2, figsize=(10, 4))
    for noise in dict.fromkeys(r["noise"] for r in rows):
        rs = sorted((r for r in rows if r["noise"] == noise), key=lambda r: r["epsilon"])
        eps = [r["epsilon"] for r in rs]
        for ax, mean, key in (
            (ax_e, "efficiency_return_mean", "efficiency_return"),
            (ax_c, "collision_rate", "collision_rate"),
        ):
            v = [r[mean] for r in rs]
            low = [a - r[f"{key}_low"] for a, r in zip(v, rs, strict=True)]
            high = [r[f"{key}_high"] - a for a, r in zip(v, rs, strict=True)]
            ax.errorbar(eps, v, yerr=[low, high], marker="o", capsize=3, label=noise)
    n = rows[0]["episodes"] if rows else 0
    for ax, label in ((ax_e, "efficiency return"), (ax_c, "collision rate (episodes)")):
        ax.axvline(5.5, color="grey", ls=":", lw=1)
        ax.set_xlabel("robust margin eps [m, m/s] (noise bounds fixed at the paper's)")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    ax_e.legend(title="noise")
    scen = rows[0]["scenario"] if rows else ""
    fig.suptitle(f"price of robustness: robust_mpc + keep_lane_max, {scen}, {n} episodes/point")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--scenario", default="intersection")
    p.add_argument("--epsilons", nargs="+", type=float, default=list(EPSILONS))
    p.add_argument("--noises", nargs="+", default=list(NOISES))
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--set", action="append", default=[], help="extra config overrides")
    p.add_argument("--episode-time", type=float, help="scenario.episode_time [s]")
    p.add_argument(
        "--out", type=Path, help="output folder (default: --json's folder, else ./robustness)"
    )
    p.add_argument("--json", type=Path, help="also write the JSON here")
    args = p.parse_args(argv)
    if args.out is None:
        args.out = args.json.parent if args.json is not None else Path("robustness")
    if args.episode_time:
        args.set = [*args.set, f"scenario.episode_time={args.episode_time}"]
    rows = measure(
        args.scenario,
        args.epsilons,
        args.noises,
        args.episodes,
        args.seed,
        args.workers,
        args.set,
    )
    args.out.mkdir(parents=True, exist_ok=True)
    text = json.dumps({"args": {k: str(v) for k, v in vars(args).items()}, "rows": rows}, indent=1)
    for path in (args.out / "robustness.json", args.json):
        if path is not None:
            path.write_text(text)
    figure(rows, args.out / "robustness.png")
    print(table(rows))
    print(f"wrote {args.out / 'robustness.json'} and {args.out / 'robustness.png'}")


if __name__ == "__main__":
    main()
