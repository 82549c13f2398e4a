"""MPC-CBF solve-time benchmark: RobustMpcCbf (OSQP) for N = 1, 5, 10 and 1-3 constrained
neighbours, and NonlinearMpcCbf (CasADi + IPOPT) on the same recorded states, in one run.

States are recorded from real closed-loop episodes (``safe_rmm.make_env(scenario,
controller=RobustMpcCbf(), seed=k)``, highway and intersection, keep-lane-max and random
actions, rand noise). Each controller then replays the recorded scenes in order (so its warm
start is realistic). The time per CAV per tick is the controller's own ``solve_time``:
selection share, problem preparation, linearisation, OSQP update + solve (or IPOPT), checks.
A case (controller, horizon, neighbours = m) collects the solves where exactly m neighbours
were constrained (the slot count is m too). Single core. Prints a table, writes JSON::

    .venv/bin/python bench/controller.py --json results/bench/controller.json
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import sys
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ[_var] = "1"

import numpy as np  # noqa: E402

import safe_rmm  # noqa: E402
from safe_rmm.baselines.scripted import SCRIPTED  # noqa: E402
from safe_rmm.control.barrier import BarrierConfig  # noqa: E402
from safe_rmm.control.mpc import RobustMpcCbf  # noqa: E402
from safe_rmm.control.mpc_model import MpcConfig  # noqa: E402
from safe_rmm.control.nmpc import NonlinearMpcCbf  # noqa: E402


def record(episodes: int) -> list:
    """Scenes of closed-loop episodes (each a list of per-tick Scene copies)."""
    runs = []
    for scenario in ("highway", "intersection"):
        for policy in ("keep_lane_max", "random"):
            ctrl = RobustMpcCbf()
            env = safe_rmm.make_env(scenario, controller=ctrl, noise="rand", seed=0)
            inner = ctrl.control
            for seed in range(episodes):
                scenes: list = []
                ctrl.control = lambda s, _in=inner, _sc=scenes: (_sc.append(copy.copy(s)),
                                                                 _in(s))[1]
                obs, _ = env.reset(seed=seed)
                pol = SCRIPTED[policy]()
                pol.reset(seed)
                while env.agents:
                    obs, *_ = env.step(pol.act(obs))
                runs.append(scenes)
    return runs


def replay(ctrl, runs: list, limit: int | None = None) -> list[tuple[float, bool, int]]:
    """(solve_time [s], fallback, n_constrained) of every CAV-tick of ``runs``."""
    out = []
    for scenes in runs:
        ctrl.reset(len(scenes[0].refs))
        for scene in scenes:
            for r in ctrl.control(scene):
                out.append((r.solve_time, r.fallback, r.info["n_constrained"]))
            if limit is not None and len(out) >= limit:
                return out
    return out


def summarise(name: str, horizon: int, m: int, rows: list) -> dict:
    sel = [r for r in rows if r[2] == m]
    t = np.array([r[0] for r in sel]) * 1e3
    return {"controller": name, "horizon": horizon, "neighbours": m,
            "median_ms": float(np.median(t)) if len(t) else None,
            "p99_ms": float(np.percentile(t, 99)) if len(t) else None,
            "fallback_rate": float(np.mean([r[1] for r in sel])) if sel else None, "n": len(sel)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path, help="write the results here")
    ap.add_argument("--episodes", type=int, default=2, help="episodes per scenario x policy")
    ap.add_argument("--nlp-ticks", type=int, default=600, help="CAV-ticks replayed by IPOPT")
    args = ap.parse_args(argv)
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    runs = record(args.episodes)
    cases = []
    for horizon in (1, 5, 10):
        for m in (1, 2, 3):
            ctrl = RobustMpcCbf(cfg=MpcConfig(horizon=horizon),
                                barrier=BarrierConfig(max_neighbours=m))
            replay(ctrl, runs[:1], limit=200)  # JIT and caches
            cases.append(summarise("robust_mpc", horizon, m, replay(ctrl, runs)))
    nlp = NonlinearMpcCbf(cfg=MpcConfig(horizon=10))
    rows = replay(nlp, runs[::2], limit=args.nlp_ticks)
    cases += [summarise("nonlinear_mpc", 10, m, rows) for m in (1, 2, 3)]
    print(f"{'controller':15s} {'N':>3s} {'nb':>3s} {'median ms':>10s} {'p99 ms':>9s} "
          f"{'fallback':>9s} {'n':>6s}")
    for c in cases:
        med = f"{c['median_ms']:.3f}" if c["n"] else "-"
        p99 = f"{c['p99_ms']:.3f}" if c["n"] else "-"
        fb = f"{c['fallback_rate']:.3f}" if c["n"] else "-"
        print(f"{c['controller']:15s} {c['horizon']:3d} {c['neighbours']:3d} {med:>10s} "
              f"{p99:>9s} {fb:>9s} {c['n']:6d}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"cases": cases, "python": sys.version.split()[0]},
                                        indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
