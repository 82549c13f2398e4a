"""The one executor stack (:mod:`safe_rmm.parallel`): results in task order, one state per worker
kept between tasks, shared arguments, progress, and a setup that runs in spawned workers only."""

from __future__ import annotations

import os
import sys

import pytest

from safe_rmm.parallel import InProcess, Processes, RayPool, make_pool

_FLAG = "SAFE_RMM_TEST_PARALLEL_SETUP"


def _setup() -> None:
    os.environ[_FLAG] = "1"


def _state(start: int) -> dict:
    return {"n": start}


def _task(state: dict, scale: int, x: int) -> tuple[int, int, int, str | None]:
    state["n"] += 1
    return x * scale, state["n"], os.getpid(), os.environ.get(_FLAG)


def _check(pool, tasks, start: int) -> list:
    counted = []
    try:
        out = pool.map(_task, tasks, shared=(3,), done=counted.append)
    finally:
        pool.close()
    assert [r[0] for r in out] == [3 * x for (x,) in tasks]  # task order
    assert sum(counted) == len(tasks)
    for pid in {r[2] for r in out}:  # each worker's state is built once and kept
        seen = [r[1] for r in out if r[2] == pid]
        assert sorted(seen) == list(range(start + 1, start + 1 + len(seen)))
    return out


def test_in_process_keeps_one_state_and_skips_setup():
    assert _FLAG not in os.environ
    pool = make_pool(1, setup=_setup, state_fn=_state, state_args=(10,))
    assert isinstance(pool, InProcess)
    out = _check(pool, [(x,) for x in range(5)], 10)
    assert {r[2] for r in out} == {os.getpid()}
    assert [r[1] for r in out] == [11, 12, 13, 14, 15]
    assert _FLAG not in os.environ and all(r[3] is None for r in out)


def test_processes_run_setup_and_keep_a_state_per_worker():
    pool = make_pool(2, setup=_setup, state_fn=_state, state_args=(0,))
    assert isinstance(pool, Processes)
    out = _check(pool, [(x,) for x in range(8)], 0)
    assert os.getpid() not in {r[2] for r in out}
    assert all(r[3] == "1" for r in out)


@pytest.mark.slow
def test_ray_actors_run_setup_and_keep_a_state_per_actor():
    ray = pytest.importorskip("ray")
    # the actors cannot import this test module: its functions travel by value
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    try:
        pool = make_pool(2, "local", setup=_setup, state_fn=_state, state_args=(0,))
        assert isinstance(pool, RayPool) and len(pool.workers) == 2
        out = _check(pool, [(x,) for x in range(8)], 0)
    finally:
        ray.shutdown()
    assert len({r[2] for r in out}) == 2 and os.getpid() not in {r[2] for r in out}
    assert all(r[3] == "1" for r in out)
