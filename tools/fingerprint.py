"""Behaviour fingerprint: seeded episodes across scenarios, controllers, noises and policies.

A structural change that claims "behaviour unchanged" runs this before and after and diffs
the two files: every :class:`EpisodeRecord` field (returns, collisions, fallback rate, the
smallest true barrier, steps) must match exactly (``repr`` of the floats, so bit for bit).

    PYTHONPATH=src python tools/fingerprint.py OUT.json [--workers 2]
    python tools/fingerprint.py --diff BEFORE.json AFTER.json

69 episodes: 3 scenarios x {robust_mpc, mpc, pid_shield, simple} x 5 noises (``adv_ctrl``
only for the barrier controllers), the scripted policy chosen by the noise's index, seed
7 + index; then the ``coordinated`` action set for robust_mpc and pid_shield under err_v
(random) and none (first_come; free_lane on the highway), seed 3.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import sys

SCENARIOS = ("highway", "intersection", "intersection_dense")
CONTROLLERS = ("robust_mpc", "mpc", "pid_shield", "simple")
NOISES = ("none", "rand", "err_t", "err_v", "adv_ctrl")
POLICIES = ("keep_lane_max", "random", "free_lane")


def cases() -> list[tuple]:
    """(scenario, controller, noise, policy, seed, action_set) of every fingerprint episode."""
    out = []
    for scen in SCENARIOS:
        for ctrl in CONTROLLERS:
            for k, noise in enumerate(NOISES):
                if noise == "adv_ctrl" and ctrl == "simple":
                    continue
                out.append((scen, ctrl, noise, POLICIES[k % len(POLICIES)], 7 + k, "paper"))
    for scen in SCENARIOS:
        for ctrl in ("robust_mpc", "pid_shield"):
            out.append((scen, ctrl, "err_v", "random", 3, "coordinated"))
            rule = "free_lane" if scen == "highway" else "first_come"
            out.append((scen, ctrl, "none", rule, 3, "coordinated"))
    return out


def play(case: tuple) -> tuple[str, str]:
    """The record of one case as ``repr`` of its fields (or the error it raised)."""
    from safe_rmm.baselines.scripted import SCRIPTED
    from safe_rmm.control.registry import make_controller
    from safe_rmm.env.cav_env import CavEnv
    from safe_rmm.eval.episode import run_episode
    from safe_rmm.eval.metrics import true_min_barrier
    from safe_rmm.settings import load_config

    scen, ctrl, noise, policy, seed, action_set = case
    key = "/".join(map(str, case))
    try:
        cfg = load_config(scen, sets=[f"planner.action_set={action_set}"])
        env = CavEnv(cfg, noise=noise, controller=make_controller(ctrl, cfg))
        pol = SCRIPTED[policy](env)

        def probe(e):
            return true_min_barrier(e.world, cfg.barrier, e.priority())

        rec = run_episode(env, pol, seed, barrier_probe=probe, spawn_probe=probe)
        return key, repr(sorted(rec.to_dict().items()))
    except Exception as exc:  # recorded, so a changed error is a diff too
        return key, f"ERROR {type(exc).__name__}: {exc}"


def diff(a_path: str, b_path: str) -> int:
    """Print the cases whose records differ; return their number."""
    a, b = (json.load(open(p)) for p in (a_path, b_path))
    bad = [k for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]
    for k in bad:
        print(f"DIFF {k}\n  A {a.get(k)}\n  B {b.get(k)}")
    print(f"{len(a)} vs {len(b)} cases, {len(bad)} differ")
    return len(bad)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", nargs="?")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--diff", nargs=2, metavar=("A", "B"))
    args = ap.parse_args()
    if args.diff:
        sys.exit(1 if diff(*args.diff) else 0)
    if not args.out:
        ap.error("give OUT.json or --diff A B")
    with mp.get_context("spawn").Pool(args.workers) as pool:
        rows = pool.map(play, cases(), chunksize=1)
    with open(args.out, "w") as f:
        json.dump(dict(rows), f, indent=0, sort_keys=True)
    print(f"{len(rows)} cases -> {args.out}")


if __name__ == "__main__":
    main()
