"""Rollout executors: serial, local processes and Ray give the same episodes for the same seeds."""

import numpy as np
import pytest

from safe_rmm.env.observation import n_features
from safe_rmm.eval.envspec import EnvSpec
from safe_rmm.marl.executors import make_executor
from safe_rmm.marl.networks import Actor
from safe_rmm.settings import load_config

SEEDS = [11, 12]


def _setup():
    cfg = load_config("highway", sets=["scenario.episode_time=3"])
    spec = EnvSpec(cfg, "rand", "simple")
    shape = (n_features(cfg.observation), spec().n_actions, 16)
    return spec, shape, Actor(*shape).state_dict()


def _same(a, b) -> bool:
    return all(
        x.stats == y.stats
        and all(
            np.array_equal(p.obs, q.obs)
            and np.array_equal(p.act, q.act)
            and np.array_equal(p.rew, q.rew)
            for p, q in zip(x.trajectories, y.trajectories, strict=True)
        )
        for x, y in zip(a, b, strict=True)
    )


def _run(spec, shape, weights, workers, address=None):
    ex = make_executor(spec, shape, workers, address)
    try:
        return ex.run(weights, SEEDS, 0.99)
    finally:
        ex.close()


def test_process_pool_equals_serial():
    spec, shape, w = _setup()
    assert _same(_run(spec, shape, w, 1), _run(spec, shape, w, 2))


@pytest.mark.slow
def test_ray_equals_local():
    ray = pytest.importorskip("ray")
    spec, shape, w = _setup()
    try:
        remote = _run(spec, shape, w, 2, "local")  # a local Ray head on loopback, 2 workers
    finally:
        ray.shutdown()
    assert _same(_run(spec, shape, w, 1), remote)
