"""Closed-loop throughput with the robust MPC-CBF in the loop (SPEC 9: >= 50x real time).

``safe_rmm.make_env(scenario, controller=RobustMpcCbf(), noise="rand")`` with its 3 CAVs, every
CAV's MPC solved at every 0.05 s control tick, driven by the scripted keep-lane-max and random
policies (``--episodes`` seeds each). One untimed warm-up episode (numba JIT, caches), then the
episodes are timed end to end (resets, policy, planner, MPC, truth model, observations).
Reports simulated seconds per wall second and per CPU second of this process (the latter is
less sensitive to other load), per scenario. Single core. Prints a table, writes JSON::

    .venv/bin/python bench/closed_loop.py --json results/bench/closed_loop.json

Before/after in the same run: ``--baseline SRC`` runs the same episodes under another tree's
``src`` folder and this one in fresh processes, alternating ``--repeats`` times (bench/ab.py);
``--baseline-rev REV`` takes the baseline from a git revision (``git archive``);
``--solvers osqp daqp`` does the same for the QP solvers of this tree (``mpc.solver``).
Prints the speed-ups and whether the target (>= 50 simulated seconds per wall second) is met,
with the machine's load.
highway-env's ``intersection-v0`` (3 controlled vehicles, no controller; ``bench/sim.py``)
runs beside for ``--peer-seconds`` in this process.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ[_var] = "1"

sys.path.insert(0, str(Path(__file__).resolve().parent))
from ab import ROOT, alternate, load_text, pin_one_core, run_worker, tree_at  # noqa: E402

SCENARIOS = ("highway", "intersection")
POLICIES = ("keep_lane_max", "random")
TARGET = 50.0


def _episode(env, policy, seed: int) -> tuple[float, int, int]:
    """Play one episode; (simulated seconds, CAV-ticks with fallback, CAV collisions)."""
    policy.reset(seed)
    obs, _ = env.reset(seed=seed)
    fallbacks = 0
    while env.agents:
        obs, _, _, _, infos = env.step(policy.act(obs))
        fallbacks += sum(bool(i.get("controller", {}).get("fallback")) for i in infos.values())
    cav = set(env.world.cav_idx.tolist())
    hits = sum(1 for c in env.world.collisions if c.i in cav or c.j in cav)
    return float(env.world.time), fallbacks, hits


def measure(
    scenario: str, episodes: int, episode_time: float | None = None, solver: str | None = None
) -> dict:
    import safe_rmm
    from safe_rmm.baselines.scripted import SCRIPTED
    from safe_rmm.control.mpc import RobustMpcCbf
    from safe_rmm.control.mpc_model import MpcConfig

    extra = {} if episode_time is None else {"episode_time": episode_time}
    ctrl = RobustMpcCbf() if solver is None else RobustMpcCbf(cfg=MpcConfig(solver=solver))
    env = safe_rmm.make_env(scenario, controller=ctrl, noise="rand", seed=0, **extra)
    _episode(env, SCRIPTED["random"](), 10_000)  # warm-up
    sim = fallbacks = hits = 0.0
    c0, w0 = time.process_time(), time.perf_counter()
    for name in POLICIES:
        for seed in range(episodes):
            s, f, h = _episode(env, SCRIPTED[name](), seed)
            sim, fallbacks, hits = sim + s, fallbacks + f, hits + h
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    env.close()
    return {
        "sim_s": sim,
        "wall_s": wall,
        "cpu_s": cpu,
        "sim_per_wall": sim / wall,
        "sim_per_cpu": sim / cpu,
        "fallback_decisions": int(fallbacks),
        "cav_collisions": int(hits),
        "episodes": episodes * len(POLICIES),
    }


def worker(out: Path, episodes: int, episode_time: float | None, solver: str | None) -> None:
    pin_one_core()
    out.write_text(
        json.dumps({sc: measure(sc, episodes, episode_time, solver) for sc in SCENARIOS})
    )


def peer(seconds: float) -> dict:
    """highway-env's intersection-v0 (3 controlled vehicles, no controller; bench/sim.py)."""
    from sim import bench_peer

    pin_one_core()
    return bench_peer("intersection-v0", seconds)


def table(results: dict[str, list[dict]]) -> dict:
    """Totals over the rounds of each version (name -> list of worker results)."""
    report = {}
    print(
        f"{'version':10s} {'scenario':13s} {'sim-s/wall-s':>13s} {'sim-s/CPU-s':>12s} "
        f"{'rounds (sim-s/wall-s)':>30s}"
    )
    for name, rounds in results.items():
        report[name] = {}
        for sc in SCENARIOS:
            rs = [r[sc] for r in rounds]
            tot = {k: sum(r[k] for r in rs) for k in ("sim_s", "wall_s", "cpu_s")}
            entry = {
                "sim_per_wall": tot["sim_s"] / tot["wall_s"],
                "sim_per_cpu": tot["sim_s"] / tot["cpu_s"],
                "rounds_sim_per_wall": [r["sim_per_wall"] for r in rs],
                "cav_collisions": sum(r["cav_collisions"] for r in rs),
                "fallback_decisions": sum(r["fallback_decisions"] for r in rs),
                **tot,
            }
            report[name][sc] = entry
            rounds_txt = ", ".join(f"{x:.1f}" for x in entry["rounds_sim_per_wall"])
            print(
                f"{name:10s} {sc:13s} {entry['sim_per_wall']:13.1f} "
                f"{entry['sim_per_cpu']:12.1f} {rounds_txt:>30s}"
            )
    names = list(report)
    for other in names[1:]:
        for sc in SCENARIOS:
            a, b = report[names[0]][sc], report[other][sc]
            print(
                f"speed-up {other}/{names[0]} {sc:13s} sim-s/wall-s "
                f"{b['sim_per_wall'] / a['sim_per_wall']:.2f}x, sim-s/CPU-s "
                f"{b['sim_per_cpu'] / a['sim_per_cpu']:.2f}x"
            )
    for name in names:
        worst = min(report[name][sc]["sim_per_wall"] for sc in SCENARIOS)
        report[name]["target_met"] = worst >= TARGET
        print(
            f"target (>= {TARGET:g} simulated seconds per wall second, one core): "
            f"{'met' if worst >= TARGET else 'NOT met'} by {name} (slowest scenario "
            f"{worst:.1f}); {load_text()}"
        )
    return report


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path, help="write the results here")
    ap.add_argument("--episodes", type=int, default=3, help="seeds per scenario x policy")
    ap.add_argument("--baseline", type=Path, help="before/after: the baseline tree's src folder")
    ap.add_argument(
        "--baseline-rev", help="before/after against this git revision's src (e.g. 417785d)"
    )
    ap.add_argument("--repeats", type=int, default=2, help="rounds per version")
    ap.add_argument(
        "--episode-time",
        type=float,
        help="shorter episodes [s] (smoke tests); default the scenario's",
    )
    ap.add_argument(
        "--solvers",
        nargs="+",
        choices=("osqp", "daqp"),
        help="before/after over QP solvers (mpc.solver) of this tree",
    )
    ap.add_argument(
        "--peer-seconds",
        type=float,
        default=10.0,
        help="wall budget of highway-env's intersection-v0 beside (0: skip)",
    )
    ap.add_argument("--solver", choices=("osqp", "daqp"), help=argparse.SUPPRESS)
    ap.add_argument("--worker", type=Path, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        worker(args.worker, args.episodes, args.episode_time, args.solver)
        return 0
    passed = ["--episodes", str(args.episodes)]
    if args.episode_time is not None:
        passed += ["--episode-time", str(args.episode_time)]
    trees = {"this": ROOT / "src"}
    if args.solvers:
        res = {s: [] for s in args.solvers}
        for r in range(args.repeats):
            for s in args.solvers if r % 2 == 0 else args.solvers[::-1]:
                print(f"  round {r + 1}/{args.repeats}: {s}", file=sys.stderr, flush=True)
                res[s].append(run_worker(Path(__file__), passed + ["--solver", s], trees["this"]))
    else:
        if args.baseline_rev and not args.baseline:
            args.baseline = tree_at(args.baseline_rev)
        if args.baseline:
            trees = {"baseline": args.baseline.resolve(), **trees}
        res = alternate(Path(__file__), passed, trees, args.repeats if args.baseline else 1)
    out = {
        "results": table(res),
        "trees": {k: str(v) for k, v in trees.items()},
        "baseline_rev": args.baseline_rev,
        "load": load_text(),
        "episodes_per_round": args.episodes * len(POLICIES),
        "target": TARGET,
    }
    if args.peer_seconds > 0:
        out["peer"] = {"intersection-v0": peer(args.peer_seconds)}
        print(
            f"{'highway-env':10s} {'intersection-v0':13s} "
            f"{out['peer']['intersection-v0']['sim_s_per_s']:13.1f}  (3 controlled "
            "vehicles, no controller)"
        )
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
