"""Evaluation episodes in a local process pool (or in-process for one worker), or on Ray.

A task is (EnvSpec, PolicySpec, seed); each worker keeps one environment and policy per
(spec, policy) pair, so results do not depend on which worker played which episode (nor on
whether it ran locally or on a Ray cluster).
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import pickle

from tqdm import tqdm

from safe_rmm.eval.episode import EpisodeRecord, SpawnFailure, play_or_skip
from safe_rmm.eval.metrics import true_min_barrier

_CACHE: dict = {}


def _probe(cfg):
    return lambda env: true_min_barrier(env.world, cfg.barrier, env.priority())


def play(
    env_spec, policy_spec, seed: int, export: str | None = None
) -> EpisodeRecord | SpawnFailure:
    """One evaluation episode (cached env and policy per process); the spawned state's barrier
    is recorded, and a seed the scenario cannot spawn comes back as a :class:`SpawnFailure`.

    ``export``: a path prefix; the episode's trajectories go to ``{export}_{seed}.npz``
    (:mod:`safe_rmm.eval.export`)."""
    key = pickle.dumps((env_spec, policy_spec))
    if key not in _CACHE:
        env = env_spec()
        _CACHE[key] = (env, policy_spec(env), _probe(env_spec.cfg))
    env, policy, probe = _CACHE[key]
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


def _init() -> None:
    import torch

    torch.set_num_threads(1)


def run_tasks(
    tasks: list[tuple],
    workers: int,
    progress: bool = True,
    desc: str = "eval",
    ray_address: str | None = None,
) -> list[EpisodeRecord | SpawnFailure]:
    """Play every (env_spec, policy_spec, seed) task; results in task order.

    ``ray_address`` (``"auto"``, ``"local"`` or host:port) sends the tasks to Ray instead of
    the local pool; ``"local"`` starts a private Ray instance with ``workers`` CPUs.
    """
    bar = tqdm(total=len(tasks), desc=desc, disable=not progress, leave=False)
    try:
        if ray_address:
            return _run_ray(tasks, workers, ray_address, bar)
        if workers <= 1:
            out = []
            for t in tasks:
                out.append(play(*t))
                bar.update()
            return out
        ctx = mp.get_context("spawn")
        with cf.ProcessPoolExecutor(workers, mp_context=ctx, initializer=_init) as pool:
            futures = [pool.submit(play, *t) for t in tasks]
            for _ in cf.as_completed(futures):
                bar.update()
            return [f.result() for f in futures]
    finally:
        bar.close()


def _run_ray(
    tasks: list[tuple], workers: int, address: str, bar
) -> list[EpisodeRecord | SpawnFailure]:
    """The tasks as Ray remote calls of :func:`play` (one CPU each)."""
    from safe_rmm.marl.ray_executor import connect

    ray = connect(address, workers)
    remote = ray.remote(num_cpus=1)(_ray_play)
    futures = [remote.remote(*t) for t in tasks]
    pending = list(futures)
    while pending:
        done, pending = ray.wait(pending, num_returns=1)
        bar.update(len(done))
    return ray.get(futures)


def _ray_play(
    env_spec, policy_spec, seed: int, export: str | None = None
) -> EpisodeRecord | SpawnFailure:
    _init()
    return play(env_spec, policy_spec, seed, export)
