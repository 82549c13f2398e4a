"""Why the robust MPC falls back: which constraints of an infeasible QP conflict, per case.

Closed-loop episodes (``safe_rmm.make_env(scenario, controller=RobustMpcCbf(), noise="rand")``,
3 CAVs, keep-lane-max and random actions, ``--episodes`` seeds each) record every QP that the
controller found infeasible (DAQP's exact verdict on the condensed QP, ``mpc.solver = daqp``).
Each is then solved again with one constraint slot left out at a time: a slot whose removal
makes the QP feasible is *sufficient* for the conflict, and its case is counted (i: preceding,
ii: lane change front/rear, iii: crossing, merge: a virtual stop before a merge, stopping: the
stopping-distance barrier); and with one slot alone: "CASE alone" when that barrier cannot be
kept even by itself (against the input bounds: full braking and steering do not satisfy its
decay condition; the other barriers are then irrelevant), split into "already its first
stage" (no input keeps the decay over the next 0.1 s: unavoidable with these bounds) and
"later stages only" (its first-stage row alone is feasible: a horizon effect, avoidable).
A QP that nothing of this repairs is tried without every barrier slot
("several barriers" if that repairs it, else "non-barrier rows": input, steering rate,
heading bounds against the initial state). The solve statuses are listed too
(``barrier_violated``: an error box already covers the ego, so no QP is solved).

Prints the fallback rate by the number of constrained vehicles and the table of conflicts,
writes JSON::

    .venv/bin/python bench/fallbacks.py --episodes 3 --json results/bench/fallbacks.json

``--compare MODE ...`` instead plays the default ``robust_mpc`` (OSQP) with each
``mpc.fallback`` mode (:mod:`safe_rmm.control.fallback`) on the same seeds, scenarios x
policies x ``--noises``, through the evaluation path (:func:`safe_rmm.eval.pool.play`: the
true minimum barrier of every decision step, collisions with a CAV), and prints per cell the
fallback rate, the smallest true barrier, collisions, and against the first mode the seeds
whose minimum barrier fell::

    .venv/bin/python bench/fallbacks.py --compare brake soft_later --episodes 50
"""

from __future__ import annotations

import argparse
import collections
import copy
import json
import os
import sys
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ[_var] = "1"

sys.path.insert(0, str(Path(__file__).resolve().parent))
from ab import pin_one_core  # noqa: E402

SCENARIOS = ("highway", "intersection")
POLICIES = ("keep_lane_max", "random")
CASE_NAMES = {0: "i preceding", 1: "ii lane front", 2: "ii lane rear", 3: "iii crossing"}


def slot_case(pd, j: int) -> str:
    """The case name of slot ``j`` of problem ``pd``."""
    from safe_rmm.control.barrier_config import STOP

    if int(pd.par[j, 4]) == STOP:
        return "stopping"
    nb = pd.selection.neighbours[j]
    return "merge (virtual stop)" if nb.virtual else CASE_NAMES[nb.case]


def record(scenario: str, policy: str, seed: int, episode_time: float | None) -> dict:
    """Ticks, fallbacks by constrained count, and the infeasible problems of one episode."""
    import safe_rmm
    from safe_rmm.baselines.scripted import SCRIPTED
    from safe_rmm.control.mpc import RobustMpcCbf
    from safe_rmm.control.mpc_model import MpcConfig

    ctrl = RobustMpcCbf(cfg=MpcConfig(solver="daqp"))
    infeasible, statuses, inner = [], collections.Counter(), ctrl.solve

    def solve(k, pd):
        before = copy.deepcopy(pd)
        status, us, extra = inner(k, pd)
        statuses[status] += 1
        if status == "primal infeasible":
            infeasible.append(before)
        return status, us, extra

    ctrl.solve = solve
    extra = {} if episode_time is None else {"episode_time": episode_time}
    env = safe_rmm.make_env(scenario, controller=ctrl, noise="rand", seed=seed, **extra)
    pol = SCRIPTED[policy]()
    pol.reset(seed)
    obs, _ = env.reset(seed=seed)
    ticks, fb = collections.Counter(), collections.Counter()
    while env.agents:
        obs, _, _, _, infos = env.step(pol.act(obs))
    for res in ctrl_log(ctrl):
        ticks[res[0]] += 1
        fb[res[0]] += res[1]
    return {"ticks": ticks, "fallbacks": fb, "infeasible": infeasible, "statuses": statuses}


def ctrl_log(ctrl) -> list:
    return getattr(ctrl, "_log", [])


def attach_log(cls) -> None:
    """Record (n_constrained, fallback) of every CAV-tick of every controller of ``cls``."""
    original = cls.result

    def result(self, *a, **k):
        r = original(self, *a, **k)
        self.__dict__.setdefault("_log", []).append((r.info["n_constrained"], int(r.fallback)))
        return r

    cls.result = result


def first_stage_feasible(pd, j: int, ctrl) -> bool:
    """Whether slot ``j``'s DT-CBF row of the first stage alone (its later stages dropped) is
    feasible: if not, no input keeps that barrier's decay over the next stage (unavoidable
    with these input bounds); if so, only the later stages conflict (a horizon effect)."""
    from safe_rmm.control.fallback import RelaxedQp

    qp = RelaxedQp(ctrl.cfg.horizon, ctrl.slots(), ctrl.cfg, soft=False)
    qp.load(pd, ctrl.cst, ctrl.w)  # only slot j is active: its later stages dropped
    return bool(qp.solve()[1])


def conflict(pd, ctrl) -> list[str]:
    """The cases whose single removal makes ``pd`` feasible, or a coarser verdict."""
    found = []
    active = [j for j in range(len(pd.active)) if pd.active[j]]
    for j in active:
        trial = copy.deepcopy(pd)
        trial.active[j] = False
        ctrl.reset(1)
        if ctrl.solve(0, trial)[1] is not None:
            found.append(slot_case(pd, j))
    for j in active:  # is one slot infeasible on its own (against the input bounds)?
        trial = copy.deepcopy(pd)
        trial.active[:] = False
        trial.active[j] = True
        ctrl.reset(1)
        if ctrl.solve(0, trial)[1] is None:
            first = first_stage_feasible(trial, j, ctrl)
            found.append(
                f"{slot_case(pd, j)} alone, "
                + ("later stages only" if first else "already its first stage")
            )
    if found:
        return found
    trial = copy.deepcopy(pd)
    trial.active[:] = False
    ctrl.reset(1)
    return ["several barriers"] if ctrl.solve(0, trial)[1] is not None else ["non-barrier rows"]


def compare(
    modes: list[str],
    episodes: int,
    episode_time: float | None,
    noises: list[str],
    scenarios: tuple[str, ...] = SCENARIOS,
    policies: tuple[str, ...] = POLICIES,
):
    """{cell "scenario/policy/noise": {mode: summary}} of ``episodes`` seeds per mode (each
    summary also has ``wall_s``, the wall time of its episodes)."""
    import time

    import numpy as np

    from safe_rmm.eval.envspec import EnvSpec
    from safe_rmm.eval.episode import EpisodeRecord
    from safe_rmm.eval.policies import PolicySpec
    from safe_rmm.eval.pool import play
    from safe_rmm.settings import load_config

    extra = [] if episode_time is None else [f"scenario.episode_time={episode_time}"]
    out: dict = {}
    cache: dict = {}  # play's env and policy per (env spec, policy spec), as a pool worker's
    print(
        f"{'cell':36s} {'fallback':>11s} {'episodes':>8s} {'fallback rate':>13s} "
        f"{'min true b':>10s} {'collisions':>10s} {'seeds b fell':>12s} {'s/episode':>9s}"
    )
    for sc in scenarios:
        for pol in policies:
            for noise in noises:
                cell = out.setdefault(f"{sc}/{pol}/{noise}", {})
                for mode in modes:
                    cfg = load_config(sc, sets=[f"mpc.fallback={mode}", *extra])
                    spec, policy = EnvSpec(cfg, noise, "robust_mpc"), PolicySpec("scripted", pol)
                    t0 = time.perf_counter()
                    recs = [play(cache, spec, policy, s) for s in range(episodes)]
                    wall = time.perf_counter() - t0
                    recs = [r for r in recs if isinstance(r, EpisodeRecord)]
                    mins = [r.min_true_barrier for r in recs]
                    cell[mode] = {
                        "episodes": len(recs),
                        "fallback_rate": float(np.mean([r.fallback_rate for r in recs])),
                        "min_true_barrier": float(min(mins)),
                        "collision_events": sum(r.collision_events for r in recs),
                        "per_seed_min_barrier": {r.seed: r.min_true_barrier for r in recs},
                        "wall_s": wall,
                    }
                    base = cell[modes[0]]["per_seed_min_barrier"]
                    fell = sum(
                        b < base[s] - 1e-9 for s, b in cell[mode]["per_seed_min_barrier"].items()
                    )
                    c = cell[mode]
                    print(
                        f"{sc + '/' + pol + '/' + noise:36s} {mode:>11s} {c['episodes']:8d} "
                        f"{c['fallback_rate']:13.3f} {c['min_true_barrier']:10.3f} "
                        f"{c['collision_events']:10d} {fell:12d} {wall / episodes:9.2f}",
                        flush=True,
                    )
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=3, help="seeds per scenario x policy")
    ap.add_argument(
        "--episode-time",
        type=float,
        help="shorter episodes [s] (smoke tests); default the scenario's",
    )
    ap.add_argument(
        "--compare",
        nargs="+",
        choices=("brake", "first_stage", "soft_later"),
        help="compare these mpc.fallback modes in closed loop instead",
    )
    ap.add_argument("--noises", nargs="+", default=["none", "err_v"], help="with --compare")
    ap.add_argument("--scenarios", nargs="+", default=SCENARIOS, help="with --compare")
    ap.add_argument("--policies", nargs="+", default=POLICIES, help="with --compare")
    ap.add_argument("--json", type=Path, help="write the results here")
    args = ap.parse_args(argv)
    pin_one_core()
    if args.compare:
        report = compare(
            args.compare,
            args.episodes,
            args.episode_time,
            args.noises,
            args.scenarios,
            args.policies,
        )
        if args.json:
            args.json.parent.mkdir(parents=True, exist_ok=True)
            args.json.write_text(json.dumps(report, indent=2))
        return 0
    from safe_rmm.control.mpc import RobustMpcCbf
    from safe_rmm.control.mpc_model import MpcConfig

    attach_log(RobustMpcCbf)
    probe = RobustMpcCbf(cfg=MpcConfig(solver="daqp"))
    report = {}
    for sc in SCENARIOS:
        ticks, fb, statuses = collections.Counter(), collections.Counter(), collections.Counter()
        sufficient, exclusive, n_inf = collections.Counter(), collections.Counter(), 0
        for pol in POLICIES:
            for seed in range(args.episodes):
                r = record(sc, pol, seed, args.episode_time)
                ticks.update(r["ticks"])
                fb.update(r["fallbacks"])
                statuses.update(r["statuses"])
                for pd in r["infeasible"]:
                    n_inf += 1
                    cases = conflict(pd, probe)
                    sufficient.update(set(cases))
                    exclusive[" + ".join(sorted(set(cases)))] += 1
        report[sc] = {
            "ticks_by_constrained": dict(ticks),
            "fallbacks_by_constrained": dict(fb),
            "statuses": dict(statuses),
            "infeasible_qps": n_inf,
            "sufficient_case": dict(sufficient),
            "repairing_sets": dict(exclusive),
        }
        print(f"== {sc}: fallback rate by constrained vehicles")
        for m in sorted(ticks):
            print(f"   {m} constrained: {fb[m]:5d} / {ticks[m]:6d} = {fb[m] / ticks[m]:.3f}")
        print(f"   statuses: {dict(statuses)}")
        print(f"   infeasible QPs: {n_inf}; a single removal of this case repairs it:")
        for name, c in sufficient.most_common():
            print(f"      {name:28s} {c:5d}  ({c / max(n_inf, 1):.2f})")
        print("   repairing sets (each infeasible QP once):")
        for name, c in exclusive.most_common():
            print(f"      {name:44s} {c:5d}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
