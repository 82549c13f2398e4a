"""Where training episodes are played: in-process, in spawned processes, or on Ray.

The pools are :mod:`safe_rmm.parallel`'s, the ones evaluation uses too. Every executor returns
the same episodes for the same (weights, seeds): an episode is a pure function of them
(:mod:`safe_rmm.marl.rollout`). Each worker (the calling process for one worker, else each
spawned process or Ray actor, one torch thread each) keeps one environment and one actor
network; the weights are sent once per batch.
"""

from __future__ import annotations

import signal
from dataclasses import dataclass
from typing import Any

import torch

from safe_rmm.marl.networks import Actor
from safe_rmm.marl.rollout import EpisodeResult, play_episode
from safe_rmm.parallel import Pool, make_pool


@dataclass
class Worker:
    """What one worker keeps between episodes: its environment and actor network."""

    env: Any
    actor: Actor


def _worker(env_fn, actor_shape: tuple[int, int, int]) -> Worker:
    return Worker(env_fn(), Actor(*actor_shape))


def _setup() -> None:
    """A spawned worker's start: one torch thread; the terminal's Ctrl-C reaches the workers
    too, but the parent decides when to stop (a solve that OSQP interrupts anyway raises
    SolveInterrupted, which the parent receives)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    torch.set_num_threads(1)


def _play(worker: Worker, weights: dict, seed: int, gamma: float, greedy: bool) -> EpisodeResult:
    worker.actor.load_state_dict(weights)
    return play_episode(worker.env, worker.actor, seed, gamma, greedy)


class Executor:
    """Plays a batch of episodes with given actor weights on a :class:`~safe_rmm.parallel.Pool`."""

    def __init__(self, pool: Pool) -> None:
        self.pool = pool

    def run(
        self, weights: dict, seeds: list[int], gamma: float, greedy: bool = False
    ) -> list[EpisodeResult]:
        tasks = [(s, gamma, greedy) for s in seeds]
        return self.pool.map(_play, tasks, shared=(weights,))

    def close(self) -> None:
        self.pool.close()


def make_executor(env_fn, actor_shape, workers: int, ray_address: str | None = None) -> Executor:
    """Ray when an address is given (``"auto"``, ``"local"`` or host:port); else in-process for
    one worker, a pool of spawned processes otherwise."""
    pool = make_pool(workers, ray_address, _setup, _worker, (env_fn, actor_shape))
    return Executor(pool)
