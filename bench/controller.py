"""MPC-CBF solve-time benchmark: RobustMpcCbf (OSQP) for N = 1, 5, 10 and 1-3 constrained
neighbours, and NonlinearMpcCbf (CasADi + IPOPT) on the same recorded states, in one run.

States are recorded from real closed-loop episodes (``safe_rmm.make_env(scenario,
controller=RobustMpcCbf(), seed=k)``, highway and intersection, keep-lane-max and random
actions, rand noise). Each controller then replays the recorded scenes in order (so its warm
start is realistic). The time per CAV per tick is the controller's own ``solve_time``:
selection share, problem preparation, linearisation, OSQP update + solve (or IPOPT), checks,
and the held retry of an unsafe lane change. A case (controller, horizon, neighbours = m)
collects the solves where exactly m neighbours were constrained (the slot count is m, plus
the stopping barrier's slot). IPOPT replays ``--nlp-ticks`` CAV-ticks spread over half of the
runs; the default QP controller replays the very same ticks once more, which gives the per-tick
speed-up (``same_states`` in the JSON). Single core. Prints a table, writes JSON::

    .venv/bin/python bench/controller.py --json results/bench/controller.json

Before/after in the same run: ``--baseline SRC`` (a ``src`` folder of another tree, see
``bench/ab.py``) replays the same scenes (``--scenes``, recorded once) with the default
``RobustMpcCbf()`` (N = 10, 3 slots) of the baseline and of this tree in fresh processes,
alternating ``--repeats`` times, and reports per scenario the median / p90 / p99 time per
CAV-tick (all ticks, and those with 3 constrained neighbours) by the wall clock and by the
thread's CPU clock (the tail of the wall clock is mostly other processes on a loaded machine),
the CPU time per CAV-tick and the fallback rate::

    .venv/bin/python bench/controller.py --baseline /tmp/base/src --json results/bench/mpc_ab.json

``--baseline-rev REV`` takes the baseline from a git revision (``git archive``), e.g. the
commit before the selection kernels: ``--baseline-rev 417785d``. The A/B modes print the
speed-up of the median tick and whether item 4's target (whole tick <= 0.2 ms median with
1-3 neighbours) is met, with the machine's load.
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import pickle
import sys
import tempfile
import time
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ[_var] = "1"

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from ab import ROOT, alternate, load_text, pin_one_core, run_worker, tree_at  # noqa: E402

SCENARIOS = ("highway", "intersection")
TARGET_MS = 0.2  # issue 21 item 4: whole tick <= 0.2 ms median with 1-3 neighbours


def record(episodes: int, episode_time: float | None = None) -> list[tuple[str, str, list]]:
    """(scenario, policy, per-tick Scene copies) of closed-loop episodes."""
    import safe_rmm
    from safe_rmm.baselines.scripted import SCRIPTED
    from safe_rmm.control.mpc import RobustMpcCbf

    runs = []
    for scenario in SCENARIOS:
        for policy in ("keep_lane_max", "random"):
            ctrl = RobustMpcCbf()
            extra = {} if episode_time is None else {"episode_time": episode_time}
            env = safe_rmm.make_env(scenario, controller=ctrl, noise="rand", seed=0, **extra)
            inner = ctrl.control
            for seed in range(episodes):
                scenes: list = []
                ctrl.control = lambda s, _in=inner, _sc=scenes: (_sc.append(copy.copy(s)), _in(s))[
                    1
                ]
                obs, _ = env.reset(seed=seed)
                pol = SCRIPTED[policy]()
                pol.reset(seed)
                while env.agents:
                    obs, *_ = env.step(pol.act(obs))
                runs.append((scenario, policy, scenes))
    return runs


def replay(ctrl, runs: list, limit: int | None = None) -> list[tuple[float, bool, int, str]]:
    """(solve_time [s], fallback, n_constrained, scenario) of every CAV-tick of ``runs``."""
    out = []
    for scenario, _, scenes in runs:
        ctrl.reset(len(scenes[0].refs))
        for scene in scenes:
            for r in ctrl.control(scene):
                out.append((r.solve_time, r.fallback, r.info["n_constrained"], scenario))
            if limit is not None and len(out) >= limit:
                return out
    return out


def stats(times_s, fallbacks=None) -> dict:
    t = np.asarray(times_s, dtype=float) * 1e3
    if not len(t):
        return {"n": 0}
    out = {
        "median_ms": float(np.median(t)),
        "p90_ms": float(np.percentile(t, 90)),
        "p99_ms": float(np.percentile(t, 99)),
        "n": int(len(t)),
    }
    if fallbacks is not None:
        out["fallback_rate"] = float(np.mean(fallbacks))
    return out


def summarise(name: str, horizon: int, m: int, rows: list) -> dict:
    sel = [r for r in rows if r[2] == m]
    s = stats([r[0] for r in sel], [r[1] for r in sel])
    return {
        "controller": name,
        "horizon": horizon,
        "neighbours": m,
        "median_ms": s.get("median_ms"),
        "p90_ms": s.get("p90_ms"),
        "p99_ms": s.get("p99_ms"),
        "fallback_rate": s.get("fallback_rate"),
        "n": s["n"],
    }


def load_or_record(path: Path | None, episodes: int, episode_time: float | None = None) -> list:
    if path is not None and path.exists():
        return pickle.loads(path.read_bytes())
    runs = record(episodes, episode_time)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(pickle.dumps(runs))
    return runs


def worker(out: Path, scenes: Path, solver: str | None = None) -> None:
    """Timed replays of the default RobustMpcCbf over the recorded scenes (A/B mode): once
    with the controller's own wall-clock ``solve_time``, once with that clock swapped for the
    thread's CPU clock (same code path; robust to other processes on a loaded machine)."""
    import types

    import safe_rmm.control.mpc as mpc_module
    from safe_rmm.control.mpc import RobustMpcCbf

    pin_one_core()
    runs = pickle.loads(scenes.read_bytes())
    if solver is None:
        ctrl = RobustMpcCbf()
    else:
        from safe_rmm.control.mpc_model import MpcConfig

        ctrl = RobustMpcCbf(cfg=MpcConfig(solver=solver))
    for run in runs:  # JIT and caches: every scenario's kernels, before any timing
        replay(ctrl, [run], limit=200)
    c0, w0 = time.process_time(), time.perf_counter()
    rows = replay(ctrl, runs)
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    mpc_module.time = types.SimpleNamespace(perf_counter=time.thread_time)
    cpu_rows = replay(ctrl, runs)
    out.write_text(json.dumps({"rows": rows, "cpu_rows": cpu_rows, "cpu_s": cpu, "wall_s": wall}))


def ab_report(results: dict[str, list[dict]]) -> dict:
    """Per version and clock: per scenario (all ticks, 3 neighbours) stats over all rounds."""
    report = {}
    for name, rounds in results.items():
        n_rows = sum(len(r["rows"]) for r in rounds)
        entry = {
            "cpu_ms_per_tick": 1e3 * sum(r["cpu_s"] for r in rounds) / n_rows,
            "rounds_cpu_ms_per_tick": [1e3 * r["cpu_s"] / len(r["rows"]) for r in rounds],
        }
        for clock, key in (("wall", "rows"), ("cpu", "cpu_rows")):
            rows = [r for res in rounds for r in res[key]]
            for sc in SCENARIOS + ("all",):
                mine = [r for r in rows if sc in ("all", r[3])]
                entry[f"{clock}/{sc}"] = stats([r[0] for r in mine], [r[1] for r in mine])
                for m in (1, 2, 3):
                    nb = [r for r in mine if r[2] == m]
                    entry[f"{clock}/{sc}_{m}nb"] = stats([r[0] for r in nb], [r[1] for r in nb])
        report[name] = entry
    print(
        f"{'version':10s} {'clock/case':24s} {'median ms':>10s} {'p90 ms':>8s} {'p99 ms':>8s} "
        f"{'fallback':>9s} {'n':>7s}"
    )
    for name, entry in report.items():
        for key, s in entry.items():
            if isinstance(s, dict) and s.get("n"):
                print(
                    f"{name:10s} {key:24s} {s['median_ms']:10.3f} {s['p90_ms']:8.3f} "
                    f"{s['p99_ms']:8.3f} {s['fallback_rate']:9.4f} {s['n']:7d}"
                )
        print(
            f"{name:10s} CPU per CAV-tick {entry['cpu_ms_per_tick']:.3f} ms "
            f"(rounds {', '.join(f'{x:.3f}' for x in entry['rounds_cpu_ms_per_tick'])})"
        )
    return report


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path, help="write the results here")
    ap.add_argument("--episodes", type=int, default=2, help="episodes per scenario x policy")
    ap.add_argument(
        "--nlp-ticks",
        type=int,
        default=1200,
        help="CAV-ticks replayed by IPOPT, spread over half of the recorded runs",
    )
    ap.add_argument("--scenes", type=Path, help="recorded scenes: loaded if present, else saved")
    ap.add_argument("--baseline", type=Path, help="A/B mode: the baseline tree's src folder")
    ap.add_argument(
        "--baseline-rev", help="A/B mode against this git revision's src (e.g. 417785d)"
    )
    ap.add_argument("--repeats", type=int, default=4, help="A/B rounds per version")
    ap.add_argument(
        "--solvers",
        nargs="+",
        choices=("osqp", "daqp"),
        help="A/B mode over QP solvers (mpc.solver) of this tree, e.g. osqp daqp",
    )
    ap.add_argument("--solver", choices=("osqp", "daqp"), help=argparse.SUPPRESS)
    ap.add_argument(
        "--episode-time",
        type=float,
        help="shorter recorded episodes [s] (smoke tests); default the scenario's",
    )
    ap.add_argument("--worker", type=Path, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        worker(args.worker, args.scenes, args.solver)
        return 0
    pin_one_core()
    if args.solvers:
        return solver_ab(args)
    if args.baseline_rev and not args.baseline:
        args.baseline = tree_at(args.baseline_rev)
    if args.baseline:
        scenes = args.scenes
        if scenes is None:  # record afresh, never reuse a stale file
            scenes = Path(tempfile.mkdtemp()) / "scenes.pkl"
        load_or_record(scenes, args.episodes, args.episode_time)
        trees = {"baseline": args.baseline.resolve(), "this": ROOT / "src"}
        res = alternate(Path(__file__), ["--scenes", str(scenes)], trees, args.repeats)
        out = ab_report(res)
        out["speedup"] = compare(out, "baseline", "this")
        out["trees"] = {k: str(v) for k, v in trees.items()}
        out["baseline_rev"] = args.baseline_rev
        if args.json:
            args.json.parent.mkdir(parents=True, exist_ok=True)
            args.json.write_text(json.dumps(out, indent=2))
        return 0
    return full(args)


def solver_ab(args) -> int:
    """The whole tick of the default RobustMpcCbf with each of ``args.solvers``, replaying the
    same recorded scenes in fresh processes, ABBA order (``--repeats`` rounds)."""
    scenes = args.scenes or Path(tempfile.mkdtemp()) / "scenes.pkl"
    load_or_record(scenes, args.episodes, args.episode_time)
    res: dict[str, list[dict]] = {s: [] for s in args.solvers}
    for r in range(args.repeats):
        for s in args.solvers if r % 2 == 0 else args.solvers[::-1]:
            print(f"  round {r + 1}/{args.repeats}: {s}", file=sys.stderr, flush=True)
            res[s].append(
                run_worker(Path(__file__), ["--scenes", str(scenes), "--solver", s], ROOT / "src")
            )
    out = ab_report(res)
    base, *rest = args.solvers
    out["speedup"] = {other: compare(out, base, other) for other in rest}
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=2))
    return 0


def compare(report: dict, base: str, other: str) -> dict:
    """Print and return the speed-up ``base`` / ``other`` of the median tick (both clocks,
    all ticks and 1-3 neighbours, CPU time per CAV-tick) and the tick target (item 4) for
    ``other``, with the machine load."""
    out: dict = {"load": load_text()}
    a, b = report[base], report[other]
    out["cpu_per_tick"] = a["cpu_ms_per_tick"] / b["cpu_ms_per_tick"]
    print(f"speed-up {base}/{other} CPU per CAV-tick {out['cpu_per_tick']:.2f}x")
    for clock in ("wall", "cpu"):
        for case in ("all", "all_1nb", "all_2nb", "all_3nb"):
            key = f"{clock}/{case}"
            sa, sb = a.get(key, {}), b.get(key, {})
            if sa.get("n") and sb.get("n"):
                out[key] = sa["median_ms"] / sb["median_ms"]
                print(f"speed-up {base}/{other} {key:14s} median {out[key]:.2f}x")
    meds = [b.get(f"wall/all_{m}nb", {}).get("median_ms") for m in (1, 2, 3)]
    meds = [x for x in meds if x is not None]
    out["target_met"] = bool(meds) and max(meds) <= TARGET_MS
    worst = f"{max(meds):.3f}" if meds else "-"
    print(
        f"target (whole tick <= {TARGET_MS} ms median, 1-3 neighbours, wall clock): "
        f"{'met' if out['target_met'] else 'NOT met'} by {other} (worst median {worst} ms); "
        f"{out['load']}"
    )
    return out


def full(args) -> int:
    from safe_rmm.control.barrier_config import BarrierConfig
    from safe_rmm.control.mpc import RobustMpcCbf
    from safe_rmm.control.mpc_model import MpcConfig
    from safe_rmm.control.nmpc import NonlinearMpcCbf

    runs = load_or_record(args.scenes, args.episodes, args.episode_time)
    cases = []
    for horizon in (1, 5, 10):
        for m in (1, 2, 3):
            ctrl = RobustMpcCbf(
                cfg=MpcConfig(horizon=horizon), barrier=BarrierConfig(max_neighbours=m)
            )
            for run in runs:  # JIT and caches: every scenario's kernels, before any timing
                replay(ctrl, [run], limit=200)
            cases.append(summarise("robust_mpc", horizon, m, replay(ctrl, runs)))
    nlp = NonlinearMpcCbf(cfg=MpcConfig(horizon=10))
    picked = runs[::2]
    per_run = max(args.nlp_ticks // len(picked), 1)
    rows = [r for run in picked for r in replay(nlp, [run], limit=per_run)]
    cases += [summarise("nonlinear_mpc", 10, m, rows) for m in (1, 2, 3)]
    same = same_states(
        rows, [r for run in picked for r in replay(RobustMpcCbf(), [run], limit=per_run)]
    )
    print(
        f"{'controller':15s} {'N':>3s} {'nb':>3s} {'median ms':>10s} {'p90 ms':>8s} "
        f"{'p99 ms':>9s} {'fallback':>9s} {'n':>6s}"
    )
    for c in cases:
        v = {
            k: f"{c[k]:.3f}" if c["n"] else "-"
            for k in ("median_ms", "p90_ms", "p99_ms", "fallback_rate")
        }
        print(
            f"{c['controller']:15s} {c['horizon']:3d} {c['neighbours']:3d} "
            f"{v['median_ms']:>10s} {v['p90_ms']:>8s} {v['p99_ms']:>9s} "
            f"{v['fallback_rate']:>9s} {c['n']:6d}"
        )
    print(
        f"same states (N = 10, >= 1 neighbour, n = {same['n']}): IPOPT median "
        f"{same['nlp_median_ms']:.3f} ms, QP {same['qp_median_ms']:.3f} ms, median per-tick "
        f"speed-up {same['speedup_median']:.1f}x"
    )
    print(load_text())
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(
            json.dumps(
                {"cases": cases, "same_states": same, "python": sys.version.split()[0]}, indent=2
            )
        )
    return 0


def same_states(nlp_rows: list, qp_rows: list) -> dict:
    """IPOPT against the default QP controller on the very same CAV-ticks (those with a
    constrained neighbour in both): medians and the median of the per-tick time ratio."""
    pairs = [(a[0], b[0]) for a, b in zip(nlp_rows, qp_rows, strict=True) if a[2] > 0 and b[2] > 0]
    t = np.asarray(pairs, dtype=float).reshape(-1, 2) * 1e3
    if not len(t):
        return {
            "n": 0,
            "nlp_median_ms": float("nan"),
            "qp_median_ms": float("nan"),
            "speedup_median": float("nan"),
        }
    return {
        "n": int(len(t)),
        "nlp_median_ms": float(np.median(t[:, 0])),
        "qp_median_ms": float(np.median(t[:, 1])),
        "speedup_median": float(np.median(t[:, 0] / t[:, 1])),
    }


if __name__ == "__main__":
    raise SystemExit(main())
