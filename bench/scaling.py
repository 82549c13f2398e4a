"""Scaling with the number of CAVs: wall and CPU time per simulated second, robust MPC in the loop.

For each scenario and ``scenario.n_cavs`` = 1 .. 8 (``--cavs``), ``safe_rmm.make_env(scenario,
controller=RobustMpcCbf(), noise="rand", n_cavs=n)`` plays ``--episodes`` seeded episodes of
the random policy (a solve per CAV every 0.05 s tick) after one untimed warm-up episode, on one
core. A count whose episodes cannot be spawned with the default spawn ranges (the scenario's
sampler gives up) is reported as such, with the error, not timed. Prints a table, writes JSON::

    .venv/bin/python bench/scaling.py --json results/bench/scaling.json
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
from ab import pin_one_core  # noqa: E402

SCENARIOS = ("highway", "intersection")


def _episode(env, policy, seed: int) -> tuple[float, int]:
    policy.reset(seed)
    obs, _ = env.reset(seed=seed)
    cav_ticks = 0
    while env.agents:
        cav_ticks += len(env.agents)
        obs, *_ = env.step(policy.act(obs))
    return float(env.world.time), cav_ticks


def measure(
    scenario: str, n_cavs: int, episodes: int, episode_time: float | None, solver: str | None
) -> dict:
    import safe_rmm
    from safe_rmm.baselines.scripted import SCRIPTED
    from safe_rmm.control.mpc import RobustMpcCbf
    from safe_rmm.control.mpc_model import MpcConfig

    extra = {} if episode_time is None else {"episode_time": episode_time}
    ctrl = RobustMpcCbf() if solver is None else RobustMpcCbf(cfg=MpcConfig(solver=solver))
    try:
        env = safe_rmm.make_env(
            scenario, controller=ctrl, noise="rand", seed=0, n_cavs=n_cavs, **extra
        )
        _episode(env, SCRIPTED["random"](), 10_000)  # warm-up (and a spawn check)
    except Exception as err:  # noqa: BLE001  (the sampler's refusal is the result)
        return {"n_cavs": n_cavs, "spawned": False, "error": f"{type(err).__name__}: {err}"}
    sim = decisions = 0.0
    c0, w0 = time.process_time(), time.perf_counter()
    for seed in range(episodes):
        s, d = _episode(env, SCRIPTED["random"](), seed)
        sim, decisions = sim + s, decisions + d
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    env.close()
    return {
        "n_cavs": n_cavs,
        "spawned": True,
        "sim_s": sim,
        "wall_s": wall,
        "cpu_s": cpu,
        "wall_per_sim_s": wall / sim,
        "cpu_per_sim_s": cpu / sim,
        "sim_per_wall": sim / wall,
        "cpu_ms_per_cav_sim_s": 1e3 * cpu / sim / n_cavs,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cavs", type=int, nargs="+", default=list(range(1, 9)))
    ap.add_argument("--episodes", type=int, default=2, help="timed episodes per count")
    ap.add_argument(
        "--episode-time",
        type=float,
        help="shorter episodes [s] (smoke tests); default the scenario's",
    )
    ap.add_argument(
        "--solver", choices=("osqp", "daqp"), help="mpc.solver (default: the config default)"
    )
    ap.add_argument("--json", type=Path, help="write the results here")
    args = ap.parse_args(argv)
    pin_one_core()
    out = {}
    print(
        f"{'scenario':13s} {'CAVs':>4s} {'wall-s/sim-s':>13s} {'CPU-s/sim-s':>12s} "
        f"{'sim-s/wall-s':>13s} {'CPU ms/CAV/sim-s':>17s}"
    )
    for sc in SCENARIOS:
        out[sc] = []
        for n in args.cavs:
            r = measure(sc, n, args.episodes, args.episode_time, args.solver)
            out[sc].append(r)
            if not r["spawned"]:
                print(f"{sc:13s} {n:4d}   not spawned: {r['error'][:70]}")
                continue
            print(
                f"{sc:13s} {n:4d} {r['wall_per_sim_s']:13.3f} {r['cpu_per_sim_s']:12.3f} "
                f"{r['sim_per_wall']:13.1f} {r['cpu_ms_per_cav_sim_s']:17.1f}",
                flush=True,
            )
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
