"""Rollouts on a Ray cluster (``pip install 'safe-rmm[ray]'``), same results as local processes.

Each Ray actor holds one environment and one actor network; episodes are dispatched round-robin
and, being pure functions of (weights, seed), come back identical to the local executors'.
"""

from __future__ import annotations

from safe_rmm.marl.rollout import EpisodeResult, Executor, init_worker, play_in_worker


def _ray():
    try:
        import ray
    except ImportError as exc:  # pragma: no cover - depends on the extra
        raise RuntimeError("Ray is not installed: pip install 'safe-rmm[ray]'") from exc
    return ray


def connect(address: str, workers: int):
    """The ``ray`` module, initialised on ``address`` (``"local"``: a private instance with
    ``workers`` CPUs) unless this process is already connected."""
    ray = _ray()
    if not ray.is_initialized():
        if address == "local":
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
        else:
            ray.init(address=address, include_dashboard=False, log_to_driver=False)
    return ray


class RayExecutor(Executor):
    """``workers`` Ray actors on the cluster at ``address`` (``"auto"``, ``"local"`` or host:port).

    ``"local"`` starts a private local Ray instance with ``workers`` CPUs.
    """

    def __init__(self, env_fn, actor_shape, workers: int, address: str = "auto") -> None:
        ray = connect(address, workers)
        remote = ray.remote(num_cpus=1)(_RolloutWorker)
        self.ray = ray
        self.workers = [remote.remote(env_fn, actor_shape) for _ in range(workers)]

    def run(
        self, weights: dict, seeds: list[int], gamma: float, greedy: bool = False
    ) -> list[EpisodeResult]:
        ref = self.ray.put(weights)
        futures = [
            self.workers[i % len(self.workers)].play.remote(ref, s, gamma, greedy)
            for i, s in enumerate(seeds)
        ]
        return self.ray.get(futures)

    def close(self) -> None:
        for w in self.workers:
            self.ray.kill(w)
        self.workers = []


class _RolloutWorker:
    def __init__(self, env_fn, actor_shape) -> None:
        init_worker(env_fn, actor_shape)

    def play(self, weights: dict, seed: int, gamma: float, greedy: bool = False) -> EpisodeResult:
        return play_in_worker(weights, seed, gamma, greedy)
