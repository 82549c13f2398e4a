"""Where episodes are played: in-process, in a pool of spawned processes, or on Ray.

Every executor returns the same episodes for the same (weights, seeds): an episode is a pure
function of them (:mod:`safe_rmm.marl.rollout`). ``SerialExecutor`` plays in-process;
``ProcessExecutor`` keeps one environment per worker process (spawned, one torch thread each);
:class:`~safe_rmm.marl.ray_executor.RayExecutor` one per Ray actor.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp

from safe_rmm.marl.networks import Actor
from safe_rmm.marl.ray_executor import RayExecutor
from safe_rmm.marl.rollout import Executor, init_worker, play_episode, play_in_worker


class SerialExecutor(Executor):
    """Everything in the calling process."""

    def __init__(self, env_fn, actor_shape: tuple[int, int, int]) -> None:
        self.env, self.actor = env_fn(), Actor(*actor_shape)

    def run(self, weights, seeds, gamma, greedy=False):
        self.actor.load_state_dict(weights)
        return [play_episode(self.env, self.actor, s, gamma, greedy) for s in seeds]


class ProcessExecutor(Executor):
    """A pool of spawned processes, each holding its own environment."""

    def __init__(self, env_fn, actor_shape: tuple[int, int, int], workers: int) -> None:
        ctx = mp.get_context("spawn")
        self.pool = cf.ProcessPoolExecutor(
            workers, mp_context=ctx, initializer=init_worker, initargs=(env_fn, actor_shape)
        )

    def run(self, weights, seeds, gamma, greedy=False):
        futures = [self.pool.submit(play_in_worker, weights, s, gamma, greedy) for s in seeds]
        return [f.result() for f in futures]

    def close(self) -> None:
        self.pool.shutdown(cancel_futures=True)


def make_executor(env_fn, actor_shape, workers: int, ray_address: str | None = None) -> Executor:
    """Ray when an address is given; else serial for one worker, a process pool otherwise."""
    if ray_address:
        return RayExecutor(env_fn, actor_shape, workers, ray_address)
    if workers <= 1:
        return SerialExecutor(env_fn, actor_shape)
    return ProcessExecutor(env_fn, actor_shape, workers)
