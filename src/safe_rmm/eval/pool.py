"""Evaluation episodes: in-process for one worker, else in spawned processes or on Ray.

A task is (EnvSpec, PolicySpec, seed[, export]); the pools are :mod:`safe_rmm.parallel`'s, the
ones training uses too. Each worker keeps one environment and policy per (spec, policy) pair,
so results do not depend on which worker played which episode (nor on whether it ran locally
or on a Ray cluster).
"""

from __future__ import annotations

import pickle

from tqdm import tqdm

from safe_rmm.eval.episode import EpisodeRecord, SpawnFailure, play_or_skip
from safe_rmm.eval.metrics import true_min_barrier
from safe_rmm.parallel import make_pool

_CACHE: dict = {}  # this process's (env, policy, probe) per pickled (env spec, policy spec)


def _probe(cfg):
    return lambda env: true_min_barrier(env.world, cfg.barrier, env.priority())


def _cache() -> dict:
    return _CACHE


def play(
    cache: dict, env_spec, policy_spec, seed: int, export: str | None = None
) -> EpisodeRecord | SpawnFailure:
    """One evaluation episode with the env and policy ``cache`` holds for this pair (built on
    first use); the spawned state's barrier is recorded, and a seed the scenario cannot spawn
    comes back as a :class:`SpawnFailure`.

    ``export``: a path prefix; the episode's trajectories go to ``{export}_{seed}.npz``
    (:mod:`safe_rmm.eval.export`)."""
    key = pickle.dumps((env_spec, policy_spec))
    if key not in cache:
        env = env_spec()
        cache[key] = (env, policy_spec(env), _probe(env_spec.cfg))
    env, policy, probe = cache[key]
    rec = play_or_skip(
        env, policy, seed, barrier_probe=probe, spawn_probe=probe, trace=export is not None
    )
    if export is not None and isinstance(rec, EpisodeRecord):
        from safe_rmm.eval.export import write_trajectory

        meta = {
            "scenario": env_spec.cfg.scenario.name,
            "noise": env_spec.noise,
            "controller": env_spec.controller,
            "policy": policy_spec.name or policy_spec.kind,
            "seed": int(seed),
        }
        write_trajectory(env, f"{export}_{seed}.npz", meta)
    return rec


def _setup() -> None:
    import torch

    torch.set_num_threads(1)


def run_tasks(
    tasks: list[tuple],
    workers: int,
    progress: bool = True,
    desc: str = "eval",
    ray_address: str | None = None,
) -> list[EpisodeRecord | SpawnFailure]:
    """Play every (env_spec, policy_spec, seed[, export]) task; results in task order.

    ``ray_address`` (``"auto"``, ``"local"`` or host:port) sends the tasks to ``workers`` Ray
    actors instead of the local pool; ``"local"`` starts a private Ray instance with
    ``workers`` CPUs.
    """
    bar = tqdm(total=len(tasks), desc=desc, disable=not progress, leave=False)
    pool = make_pool(workers, ray_address, _setup, _cache)
    try:
        return pool.map(play, tasks, done=bar.update)
    finally:
        pool.close()
        bar.close()
