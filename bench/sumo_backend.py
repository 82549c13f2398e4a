"""SUMO backend throughput beside the built-in one: simulated seconds per wall-clock second.

For each scenario (``intersection``, ``highway``) and controller (``simple``, ``robust_mpc``), the
same scripted policy ``keep_lane_max`` (every CAV sends action 0) runs on

* ``builtin``: the built-in simulator as shipped (the fused numba fast path where the controller
  allows it, i.e. ``simple``);
* ``builtin_generic``: the built-in simulator on the generic per-tick path (``fused=False``), the
  same Python loop as the SUMO backend takes, to separate SUMO's cost from the fast path's gain;
* ``sumo``: HDVs in Eclipse SUMO through libsumo (``env.backend = "sumo"``).

All cases run in this one process on one core, one after the other, with the same episode seeds
(1, 2, ...). Each case plays one untimed warm-up episode (numba JIT, the netconvert cache), then
whole episodes until ``--seconds`` of wall time have passed (resets inside the timed window).
Prints a table and the sumo / builtin ratios, and writes JSON (``--json``).

    .venv/bin/python bench/sumo_backend.py --seconds 10 --json results/bench/sumo.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ[_var] = "1"  # single core: must be set before numpy / numba are imported

sys.path.insert(0, str(Path(__file__).resolve().parent))
from ab import dist_version, pin_one_core  # noqa: E402

SCENARIOS = ("intersection", "highway")
CONTROLLERS = ("simple", "robust_mpc")
KEEP_LANE_MAX = 0


def _env(scenario: str, controller: str, case: str, episode_time: float | None = None):
    from safe_rmm.control.registry import make_controller
    from safe_rmm.env.cav_env import CavEnv
    from safe_rmm.settings import load_config

    backend = "sumo" if case == "sumo" else "builtin"
    sets = [f"env.backend={backend}"]
    if episode_time is not None:
        sets.append(f"scenario.episode_time={episode_time}")
    cfg = load_config(scenario, sets=sets)
    return CavEnv(cfg, controller=make_controller(controller, cfg), fused=case != "builtin_generic")


def _episode(env, seed: int) -> tuple[float, int, bool]:
    """Play one episode; returns (simulated seconds, decisions, collided)."""
    env.reset(seed=seed)
    decisions = 0
    while env.agents:
        decisions += len(env.agents)
        env.step(dict.fromkeys(env.agents, KEEP_LANE_MAX))
    return env.world.time, decisions, bool(env.world.collisions)


def bench_case(
    scenario: str, controller: str, case: str, budget: float, episode_time: float | None = None
) -> dict[str, Any]:
    env = _env(scenario, controller, case, episode_time)
    _episode(env, 0)  # warm-up
    sim, decisions, episodes, collided = 0.0, 0, 0, 0
    t0 = time.perf_counter()
    while (wall := time.perf_counter() - t0) < budget:
        s, d, c = _episode(env, episodes + 1)
        sim, decisions, episodes, collided = sim + s, decisions + d, episodes + 1, collided + c
    wall = time.perf_counter() - t0
    env.close()
    return {
        "sim_s_per_s": sim / wall,
        "decisions_per_s": decisions / wall,
        "episodes": episodes,
        "collision_episodes": collided,
        "sim_s": sim,
        "wall_s": wall,
    }


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="wall budget per case")
    parser.add_argument("--json", type=Path, default=Path("results/bench/sumo.json"))
    parser.add_argument("--scenario", choices=SCENARIOS, action="append")
    parser.add_argument("--controller", choices=CONTROLLERS, action="append")
    parser.add_argument(
        "--episode-time",
        type=float,
        help="shorter episodes [s] (smoke tests); default the scenario's",
    )
    args = parser.parse_args(argv)
    pin_one_core()

    result: dict[str, Any] = {"cases": {}, "ratios": {}}
    for scenario in args.scenario or SCENARIOS:
        for controller in args.controller or CONTROLLERS:
            cases = (
                ("builtin", "builtin_generic", "sumo")
                if controller == "simple"
                else ("builtin", "sumo")
            )  # robust_mpc never fuses: builtin is the generic path
            for case in cases:
                name = f"{scenario}/{controller}/{case}"
                print(f"running {name} for {args.seconds:g} s ...", file=sys.stderr, flush=True)
                result["cases"][name] = bench_case(
                    scenario, controller, case, args.seconds, args.episode_time
                )
            key = f"{scenario}/{controller}"
            sumo = result["cases"][f"{key}/sumo"]["sim_s_per_s"]
            result["ratios"][key] = {
                f"sumo/{c}": sumo / result["cases"][f"{key}/{c}"]["sim_s_per_s"]
                for c in cases
                if c != "sumo"
            }
    result["machine"] = {
        "platform": platform.platform(),
        "python": platform.python_version(),
        "cpu_count": os.cpu_count(),
        "cores_used": 1,
    }
    result["versions"] = {
        d: dist_version(d) for d in ("safe-rmm", "eclipse-sumo", "libsumo", "numpy", "numba")
    }

    print(f"{'case':<40}{'sim-s / wall-s':>16}{'decisions / s':>16}{'episodes':>10}")
    for name, r in result["cases"].items():
        print(
            f"{name:<40}{r['sim_s_per_s']:>16.1f}{r['decisions_per_s']:>16.1f}{r['episodes']:>10d}"
        )
    for key, ratios in result["ratios"].items():
        print(f"ratio {key}: " + ", ".join(f"{k} {v:.3f}" for k, v in ratios.items()))

    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.json}", file=sys.stderr)
    return result


if __name__ == "__main__":
    main()
