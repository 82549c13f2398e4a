"""The one executor stack (:mod:`safe_rmm.parallel`): results in task order, one state per worker
kept between tasks, shared arguments, progress, and a setup that runs in spawned workers only."""

from __future__ import annotations

import os
import signal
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


_PARENT = """
import sys, time
from pathlib import Path

def task(state, out, k):
    from safe_rmm.stop import StopSignals
    import os
    Path(out, f"start{k}").write_text(str(os.getpid()))
    if k == 0:  # a long job that stops at a safe point on a signal, like a training run
        with StopSignals() as stop:
            t0 = time.monotonic()
            while not stop.signum and time.monotonic() - t0 < 6.0:
                time.sleep(0.05)
            if stop.signum:
                Path(out, "stopped0").write_text(str(stop.signum))
    return k

if __name__ == "__main__":
    out, kind = sys.argv[1], sys.argv[2]
    if kind == "watched":
        from safe_rmm.parallel import Processes
        Processes(1).map(task, [(out, 0), (out, 1)])
    else:  # the negative control: a bare process pool
        import concurrent.futures as cf, multiprocessing as mp
        with cf.ProcessPoolExecutor(1, mp_context=mp.get_context("spawn")) as pool:
            list(pool.map(task, [None, None], [out, out], [0, 1]))
"""


def _alive(pid: int) -> bool:
    try:
        state = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()[0]
    except FileNotFoundError:
        return False
    return state != "Z"  # a zombie nobody reaps is gone too


def _wait_for(cond, timeout: float) -> bool:
    import time

    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.05)
    return cond()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("kind", ["watched", "bare"])
def test_a_worker_never_outlives_the_process_that_started_it(tmp_path, kind):
    """Killing the parent (SIGKILL: nothing of it runs) stops its worker's task at the task's
    safe point and ends the worker before the queued task starts; a bare process pool (the
    negative control) leaves an orphan that goes on to the queued task."""
    import subprocess
    import time

    script = tmp_path / "parent.py"
    script.write_text(_PARENT)
    parent = subprocess.Popen([sys.executable, str(script), str(tmp_path), kind])
    try:
        assert _wait_for((tmp_path / "start0").exists, 120.0)
        time.sleep(0.2)
        parent.kill()
        parent.wait()
        worker = int((tmp_path / "start0").read_text())
        if kind == "watched":
            assert _wait_for(lambda: not _alive(worker), 20.0)
            assert (tmp_path / "stopped0").read_text() == str(int(signal.SIGTERM))
            time.sleep(1.0)
            assert not (tmp_path / "start1").exists()
        else:
            assert _wait_for((tmp_path / "start1").exists, 30.0)
            assert not (tmp_path / "stopped0").exists()
    finally:
        parent.kill()
        for f in tmp_path.glob("start*"):
            pid = int(f.read_text())
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
