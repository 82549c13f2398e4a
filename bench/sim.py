"""Simulator throughput benchmark: safe_rmm's environment vs. highway-env.

Measures simulated seconds per wall-clock second and agent decisions per second for

* ours: ``safe_rmm.make_env(scenario, seed=k, fused=True)`` for ``intersection`` and ``highway``
  (default controller, lane keeping, on its fused fast path), every agent sending action 0
  (KEEP_LANE_MAX, "full throttle"); with ``--generic`` also on the generic per-tick path
  (``fused=False``), side by side (``fused_speedup``);
* peer: highway-env 1.12.1 ``intersection-v0`` and ``highway-fast-v0`` with 3 controlled
  vehicles (MultiAgentAction of DiscreteMetaAction, MultiAgentObservation of Kinematics),
  every controlled vehicle sending IDLE (1), rendering off.

Each case runs one untimed warm-up episode (numba JIT, caches), then steps for ``--seconds`` of
wall time; resets between episodes are inside the timed window for both sides. Everything runs
on a single core. Prints a table plus the ours/peer ratios and writes JSON (``--json``).

    .venv/bin/python bench/sim.py --seconds 10 --json results/bench/sim.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ[_var] = "1"  # single core: must be set before numpy / numba are imported

sys.path.insert(0, str(Path(__file__).resolve().parent))
import numpy as np  # noqa: E402
from ab import dist_version, pin_one_core  # noqa: E402

OURS = ("intersection", "highway")
PEER = ("intersection-v0", "highway-fast-v0")
PAIRS = {"intersection": "intersection-v0", "highway": "highway-fast-v0"}
N_CONTROLLED = 3
KEEP_LANE_MAX = 0  # our action index
IDLE = 1  # highway-env DiscreteMetaAction index
TARGET_RATIO = 100


def _timed(
    episode_step: Callable[[], tuple[int, bool]],
    reset: Callable[[int], None],
    dt: float,
    budget: float,
) -> dict[str, float]:
    """Warm up one episode, then step for ``budget`` wall seconds; reset after each episode."""
    reset(0)
    while not episode_step()[1]:
        pass
    seed, steps, decisions, episodes = 1, 0, 0, 0
    reset(seed)
    t0 = time.perf_counter()
    while (wall := time.perf_counter() - t0) < budget:
        n, done = episode_step()
        steps, decisions = steps + 1, decisions + n
        if done:
            episodes, seed = episodes + 1, seed + 1
            reset(seed)
    return {
        "sim_s_per_s": steps * dt / wall,
        "decisions_per_s": decisions / wall,
        "episodes": episodes,
        "steps": steps,
        "wall_s": wall,
        "dt": dt,
    }


def bench_ours(
    scenario: str, budget: float, episode_time: float | None = None, fused: bool = True
) -> dict[str, float]:
    """Ours with the default (lane-keeping) controller; ``fused``: the fused decision loop
    (:func:`safe_rmm.control.fused_kernel.run_decision`), else the per-tick generic path."""
    import safe_rmm

    extra = {} if episode_time is None else {"episode_time": episode_time}
    env = safe_rmm.make_env(scenario, seed=0, fused=fused, **extra)

    def reset(seed: int) -> None:
        env.reset(seed=seed)

    def step() -> tuple[int, bool]:
        actions = {agent: KEEP_LANE_MAX for agent in env.agents}
        env.step(actions)
        return len(actions), not env.agents

    out = _timed(step, reset, float(env.decision_period), budget)
    env.close()
    return out


def _peer_config() -> dict[str, Any]:
    return {
        "controlled_vehicles": N_CONTROLLED,
        "action": {"type": "MultiAgentAction", "action_config": {"type": "DiscreteMetaAction"}},
        "observation": {
            "type": "MultiAgentObservation",
            "observation_config": {"type": "Kinematics"},
        },
    }


def bench_peer(env_id: str, budget: float) -> dict[str, float]:
    import gymnasium as gym
    import highway_env  # noqa: F401  (registers the envs)

    # gymnasium warns that intersection-v0 is superseded by v2; v0 is the agreed baseline.
    warnings.filterwarnings("ignore", message=".*is out of date.*")
    # highway-env 1.12 takes the config as a constructor kwarg (applied before the first reset).
    env = gym.make(env_id, config=_peer_config(), render_mode=None)
    action = (IDLE,) * N_CONTROLLED

    def reset(seed: int) -> None:
        env.reset(seed=seed)

    def step() -> tuple[int, bool]:
        _, _, terminated, truncated, _ = env.step(action)
        return N_CONTROLLED, bool(terminated or truncated)

    out = _timed(step, reset, 1.0 / env.unwrapped.config["policy_frequency"], budget)
    env.close()
    return out


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="wall budget per case")
    parser.add_argument("--json", type=Path, default=Path("results/bench/sim.json"))
    parser.add_argument("--only", choices=("ours", "peer", "both"), default="both")
    parser.add_argument(
        "--generic",
        action="store_true",
        help="also time ours on the generic per-tick path (fused=False), for the fused loop's "
        "speed-up",
    )
    parser.add_argument(
        "--episode-time",
        type=float,
        help="shorter episodes of ours [s] (smoke tests); default the scenario's",
    )
    args = parser.parse_args(argv)
    pin_one_core()

    result: dict[str, Any] = {"ours": {}, "peer": {}}
    cases = [("ours", s, bench_ours) for s in OURS] + [("peer", p, bench_peer) for p in PEER]
    for side, name, fn in cases:
        if args.only in (side, "both"):
            print(f"running {side}/{name} for {args.seconds:g} s ...", file=sys.stderr, flush=True)
            extra = {"episode_time": args.episode_time} if side == "ours" else {}
            result[side][name] = fn(name, args.seconds, **extra)

    if args.generic and args.only != "peer":
        result["ours_generic"] = {}
        for name in OURS:
            print(f"running ours-generic/{name} ...", file=sys.stderr, flush=True)
            extra = {"episode_time": args.episode_time}
            result["ours_generic"][name] = bench_ours(name, args.seconds, fused=False, **extra)
        result["fused_speedup"] = {
            name: result["ours"][name]["sim_s_per_s"] / result["ours_generic"][name]["sim_s_per_s"]
            for name in OURS
        }
    result["ratios"] = {
        ours: result["ours"][ours]["sim_s_per_s"] / result["peer"][peer]["sim_s_per_s"]
        if ours in result["ours"] and peer in result["peer"]
        else None
        for ours, peer in PAIRS.items()
    }
    result["target_ratio"] = TARGET_RATIO
    result["machine"] = {
        "platform": platform.platform(),
        "python": platform.python_version(),
        "cpu_count": os.cpu_count(),
        "cores_used": 1,
    }
    result["versions"] = {
        "numpy": np.__version__,
        "highway_env": dist_version("highway-env"),
        "safe_rmm": dist_version("safe-rmm"),
    }

    print(f"{'case':<24}{'sim-s / wall-s':>16}{'decisions / s':>16}{'episodes':>10}")
    for side in ("ours", "ours_generic", "peer"):
        for name, r in result.get(side, {}).items():
            print(
                f"{side + '/' + name:<24}{r['sim_s_per_s']:>16.1f}"
                f"{r['decisions_per_s']:>16.1f}{r['episodes']:>10d}"
            )
    for name, ratio in result.get("fused_speedup", {}).items():
        print(f"fused / generic path, {name}: {ratio:.2f}x")
    for ours, ratio in result["ratios"].items():
        if ratio is not None:
            print(f"ratio {ours} / {PAIRS[ours]}: {ratio:.1f}x (target {TARGET_RATIO}x)")

    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.json}", file=sys.stderr)
    return result


if __name__ == "__main__":
    main()
