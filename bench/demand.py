"""Headroom of the crossing order against demand on ``intersection_dense`` (issue 16, item 2).

For each demand setting (a set of ``scenario.*`` overrides: CAV count, spawn distances, speeds,
HDV count), the cheap policies ``keep_lane_max``, ``first_come`` and ``random`` play the same
episode seeds over the robust MPC under the coordinated action set (as in
``bench/headroom.py``). Two headroom figures per setting, each the paired difference to
``keep_lane_max`` with a 95 % t-interval, absolute and as a share of ``keep_lane_max``'s mean
efficiency return:

* ``first_come``: the practical rule;
* ``best_of``: per episode the better collision-free one of ``keep_lane_max`` (the index order)
  and ``first_come``, a free lower bound on ``order_oracle`` (both are among its candidates),
  computed from the rollouts already played.

``--oracle`` adds ``order_oracle`` (slow) at every setting. Settings are named
``key=value;key=value`` with the keys of :class:`~safe_rmm.scenarios.intersection_dense.
IntersectionDenseConfig` (``--setting "n_cavs=8;cav_spawn_range=[10,30]"``); the default grid
is :data:`GRID`.

    nice .venv/bin/python bench/demand.py --episodes 8 --workers 1 --json demand.json
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from headroom import measure, paired  # noqa: E402

GRID = (
    "n_cavs=6",
    "n_cavs=7",
    "n_cavs=8",
    "n_cavs=6;cav_spawn_range=[10,30]",
    "n_cavs=6;n_hdvs=0",
    "n_cavs=6;cav_spawn_range=[10,25];cav_speed_range=[8,11]",
)
CHEAP = ("keep_lane_max", "first_come", "random")
SHORT = (*CHEAP, "order_oracle")


def sets_of(setting: str) -> list[str]:
    """``--set`` items of a setting ``key=value;key=value`` (``scenario.`` prefixed)."""
    return [f"scenario.{kv.strip()}" for kv in setting.split(";") if kv.strip()]


def returns(cell: dict) -> np.ndarray:
    """(episodes,) efficiency returns of a cell, -inf where a CAV collided."""
    return np.array([-np.inf if r["collided"] else r["efficiency_return"] for r in cell["records"]])


def headroom(cells: dict[str, dict]) -> dict:
    """One setting's row from its cells by policy (one noise model)."""
    base = cells["keep_lane_max"]
    ref = base["efficiency_return_mean"]
    klm = np.array([r["efficiency_return"] for r in base["records"]])
    row = {"episodes": base["episodes"], "keep_lane_max": ref}
    series = {p: np.array([r["efficiency_return"] for r in c["records"]]) for p, c in cells.items()}
    if "first_come" in cells:
        best = np.max([returns(cells[p]) for p in ("keep_lane_max", "first_come")], axis=0)
        series["best_of"] = np.where(np.isfinite(best), best, klm)  # all collided: the baseline
    for name, value in series.items():
        if name == "keep_lane_max":
            continue
        m, lo, hi = paired(value - klm)
        row[name] = {"diff": m, "low": lo, "high": hi, "share": m / ref}
        row[name] |= {"share_low": lo / ref, "share_high": hi / ref}
    row["collision_episodes"] = {p: c["collision_episodes"] for p, c in cells.items()}
    row["returns"] = {p: v.tolist() for p, v in series.items()}  # per episode, paired
    row["seconds_per_episode"] = {p: c["seconds_per_episode"] for p, c in cells.items()}
    return row


def interval(h: dict) -> str:
    """``+x.x [+lo, +hi]`` per cent of a headroom entry."""
    return f"{100 * h['share']:+.1f} [{100 * h['share_low']:+.1f}, {100 * h['share_high']:+.1f}]"


def table(rows: list[dict]) -> str:
    cols = ["first_come", "best_of", "random", "order_oracle"]
    cols = [c for c in cols if any(c in r for r in rows)]
    head = f"{'setting':<54}{'eps':>4}{'KLM ret':>9}" + "".join(
        f"{c + ' % [95% CI]':>26}" for c in cols
    )
    lines = [head + f"{'coll':>14}", "-" * (len(head) + 14)]
    for r in rows:
        cells = "".join(f"{interval(r[c]) if c in r else '-':>26}" for c in cols)
        coll = "/".join(str(r["collision_episodes"].get(p, "-")) for p in SHORT)
        lines.append(
            f"{r['setting']:<54}{r['episodes']:>4}{r['keep_lane_max']:>9.3f}{cells}{coll:>12}"
        )
    lines.append("coll: collision episodes of " + "/".join(SHORT))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--setting", action="append", default=None, help=f"default: {GRID}")
    p.add_argument("--noise", default="none")
    p.add_argument("--episodes", type=int, default=8)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--set", action="append", default=[], help="extra config overrides")
    p.add_argument("--episode-time", type=float, help="scenario.episode_time [s]")
    p.add_argument("--policies", nargs="+", default=list(CHEAP), help="keep_lane_max first")
    p.add_argument("--oracle", action="store_true", help="also order_oracle (slow)")
    p.add_argument("--oracle-budget", type=int, default=24, help="oracle rollouts per episode")
    p.add_argument("--json", "--out", dest="out", type=Path, default=Path("demand.json"))
    args = p.parse_args(argv)
    os.environ["SAFE_RMM_ORACLE_BUDGET"] = str(args.oracle_budget)
    extra = list(args.set)
    if args.episode_time:
        extra.append(f"scenario.episode_time={args.episode_time}")
    pols = tuple(dict.fromkeys(["keep_lane_max", *args.policies]))
    pols += ("order_oracle",) if args.oracle else ()
    rows: list[dict] = []
    for setting in args.setting or GRID:
        cells = measure(
            "intersection_dense",
            [args.noise],
            pols,
            args.episodes,
            args.seed,
            args.workers,
            [*sets_of(setting), *extra],
        )
        rows.append(
            {"setting": setting, "noise": args.noise} | headroom({c["policy"]: c for c in cells})
        )
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(
            json.dumps({"args": {k: str(v) for k, v in vars(args).items()}, "rows": rows}, indent=1)
        )
    print(table(rows))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
