"""The order oracle's search: pair-swap local search against the exact search (issue 16).

On the same episodes (the evaluation's episode seeds, robust MPC, coordinated set with
``intent_levels = n_cavs``), per episode: the local search alone (``sweep`` off, at most
``--budget`` rollouts) and the exact search (local search, then every other permutation, at
most ``--cap`` rollouts; exact when it covers all ``n_cavs!`` orders). Both skip the orders
that provably replay a simulated one (:mod:`safe_rmm.baselines.order_search`). Printed and
written per episode: the value each plays (efficiency return, first-come rule included as in
the oracle), rollouts, orders covered, exact or not, seconds; and the mean gap.

    nice .venv/bin/python bench/oracle.py --episodes 2 --json oracle.json
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from headroom import config  # noqa: E402

from safe_rmm.baselines.coordination import OrderOracle  # noqa: E402
from safe_rmm.control.registry import make_controller  # noqa: E402
from safe_rmm.env.cav_env import CavEnv  # noqa: E402
from safe_rmm.eval.evaluate import episode_seeds  # noqa: E402


def played_value(oracle: OrderOracle, seed) -> float:
    order = oracle.last_search["order"]
    return oracle.value(order if isinstance(order, str) else tuple(order), seed)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--scenario", default="intersection_dense")
    p.add_argument("--noise", default="none")
    p.add_argument("--episodes", type=int, default=2)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--budget", type=int, default=24, help="local search rollouts")
    p.add_argument("--cap", type=int, default=400, help="exact search rollouts at most")
    p.add_argument("--set", action="append", default=[], help="extra config overrides")
    p.add_argument("--episode-time", type=float, help="scenario.episode_time [s]")
    p.add_argument("--json", "--out", dest="out", type=Path, default=Path("oracle.json"))
    args = p.parse_args(argv)
    sets = list(args.set)
    if args.episode_time:
        sets.append(f"scenario.episode_time={args.episode_time}")
    cfg = config(args.scenario, sets)
    env = CavEnv(cfg, args.noise, make_controller("robust_mpc", cfg))
    searches = {
        "local": OrderOracle(env, args.budget, sweep=False),
        "exact": OrderOracle(env, args.cap, sweep=True),
    }
    rows = []
    for seed in episode_seeds(args.seed, args.episodes):
        row: dict = {"seed": int(seed)}
        for name, oracle in searches.items():
            t0 = time.perf_counter()
            oracle.reset(seed)
            row[name] = dict(oracle.last_search) | {
                "value": played_value(oracle, seed),
                "wall": time.perf_counter() - t0,
            }
        rows.append(row)
        print(
            f"  seed {seed}: local {row['local']['value']:.4f} "
            f"({row['local']['rollouts']} rollouts, {row['local']['wall']:.0f} s), exact "
            f"{row['exact']['value']:.4f} ({row['exact']['rollouts']} rollouts, "
            f"{row['exact']['covered']} orders, exact={row['exact']['exact']}, "
            f"{row['exact']['wall']:.0f} s)",
            flush=True,
        )
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(
            json.dumps({"args": {k: str(v) for k, v in vars(args).items()}, "rows": rows}, indent=1)
        )
    head = f"{'seed':>12}{'local':>9}{'rolls':>6}{'exact':>9}{'rolls':>6}{'orders':>7}"
    head += f"{'proved':>7}{'s loc':>7}{'s ex':>7}"
    lines = [f"{args.scenario} {args.noise} n_cavs={cfg.scenario.n_cavs}", head, "-" * len(head)]
    for r in rows:
        lo, ex = r["local"], r["exact"]
        lines.append(
            f"{r['seed']:>12}{lo['value']:>9.4f}{lo['rollouts']:>6}{ex['value']:>9.4f}"
            f"{ex['rollouts']:>6}{ex['covered']:>7}{ex['exact']!s:>7}{lo['wall']:>7.0f}{ex['wall']:>7.0f}"
        )
    gap = np.array([r["exact"]["value"] - r["local"]["value"] for r in rows])
    lines.append(f"mean exact - local: {np.mean(gap):+.4f} (max {np.max(gap):+.4f})")
    print("\n".join(lines))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
