"""Where work runs: in this process, in a pool of spawned processes, or on Ray.

One stack serves the training rollouts (:mod:`safe_rmm.marl.executors`) and the evaluation
episodes (:mod:`safe_rmm.eval.pool`). A :class:`Pool` calls a module-level function on every
task and returns the results in task order: ``fn(state, *shared, *task)``, where ``state`` is
what this worker keeps between tasks (built once per worker by ``state_fn(*state_args)``, e.g.
an environment) and ``shared`` are arguments common to every task of one call (sent once to
Ray). ``setup`` runs once in every spawned process or Ray actor before its state is built
(thread counts, signals), never in the calling process. The callers make each task a pure
function of its arguments, so results do not depend on where, or in which worker, it ran.

A spawned worker never outlives the process that started it: a watcher thread
(:func:`_watch_parent`) notices when that process is gone (killed, or stopped by a signal it
does not handle), sends the worker SIGTERM (a training run then stops at its next safe point
with a checkpoint; other work ends at once) and no further task starts in it. Without it, the
pool's queued tasks would go on running in orphans, writing the run folders that a restarted
command writes too. :func:`stop_workers` passes a signal on to this process's workers.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import os
import signal
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

_STATE: list = []  # this spawned process's worker state (one pool per process)
_ORPHANED = threading.Event()  # set in a worker once the process that started it is gone
_TASK = threading.Lock()  # held while a worker runs a task
PARENT_POLL = 0.5  # [s] how often a worker checks that the process that started it lives


class Pool:
    """Runs tasks somewhere; subclasses choose where."""

    def map(
        self,
        fn: Callable,
        tasks: Sequence[tuple],
        shared: tuple = (),
        done: Callable[[int], Any] | None = None,
    ) -> list:
        """``fn(state, *shared, *task)`` for every task, in task order; ``done(n)`` is called
        as ``n`` more tasks complete (a progress bar's ``update``)."""
        raise NotImplementedError

    def close(self) -> None:
        pass


class InProcess(Pool):
    """Everything in the calling process, one task after another."""

    def __init__(self, state_fn: Callable = dict, state_args: tuple = ()) -> None:
        self.state = state_fn(*state_args)

    def map(self, fn, tasks, shared=(), done=None):
        out = []
        for task in tasks:
            out.append(fn(self.state, *shared, *task))
            if done is not None:
                done(1)
        return out


def _watch_parent(parent: int) -> None:
    """In a spawned worker: wait until the process ``parent`` (pid) is no longer this one's
    parent, then mark the worker orphaned, send it SIGTERM and end it once its task (if any)
    has stopped."""
    while os.getppid() == parent:
        time.sleep(PARENT_POLL)
    _ORPHANED.set()
    os.kill(os.getpid(), signal.SIGTERM)
    with _TASK:
        os._exit(1)


def _start(setup: Callable | None, state_fn: Callable, state_args: tuple, parent: int) -> None:
    threading.Thread(target=_watch_parent, args=(parent,), daemon=True).start()
    if setup is not None:
        setup()
    _STATE[:] = [state_fn(*state_args)]


def _call(fn: Callable, shared: tuple, task: tuple):
    with _TASK:
        if _ORPHANED.is_set():  # queued before the parent went: nobody waits for it
            os._exit(1)
        return fn(_STATE[0], *shared, *task)


def stop_workers(signum: int) -> None:
    """Send ``signum`` to every live worker process this process started (e.g. from
    :class:`~safe_rmm.stop.StopSignals`' ``on_signal``: a ``kill`` reaches only this process, a
    terminal's Ctrl-C the whole process group)."""
    for child in mp.active_children():
        if child.pid is not None:
            os.kill(child.pid, signum)


class Processes(Pool):
    """A pool of ``workers`` spawned processes, each keeping its own state."""

    def __init__(
        self,
        workers: int,
        setup: Callable | None = None,
        state_fn: Callable = dict,
        state_args: tuple = (),
    ) -> None:
        self.pool = cf.ProcessPoolExecutor(
            workers,
            mp_context=mp.get_context("spawn"),
            initializer=_start,
            initargs=(setup, state_fn, state_args, os.getpid()),
        )

    def map(self, fn, tasks, shared=(), done=None):
        futures = [self.pool.submit(_call, fn, shared, task) for task in tasks]
        if done is not None:
            for _ in cf.as_completed(futures):
                done(1)
        return [f.result() for f in futures]

    def close(self) -> None:
        self.pool.shutdown(cancel_futures=True)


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


class _RayWorker:
    """One Ray actor: its setup and state, then tasks (Ray resolves the shared arguments'
    object references, passed at the top level)."""

    def __init__(self, setup, state_fn, state_args) -> None:
        if setup is not None:
            setup()
        self.state = state_fn(*state_args)

    def call(self, fn, *args):
        return fn(self.state, *args)


class RayPool(Pool):
    """``workers`` Ray actors (one CPU each) on the cluster at ``address`` (``"auto"``,
    ``"local"``: a private local instance with ``workers`` CPUs, or host:port); tasks are
    dealt round-robin and the shared arguments put in the object store once per call.

    At most as many actors as the cluster has CPUs: an actor without one would never start,
    and the tasks dealt to it would never run."""

    def __init__(
        self,
        workers: int,
        address: str = "auto",
        setup: Callable | None = None,
        state_fn: Callable = dict,
        state_args: tuple = (),
    ) -> None:
        ray = self.ray = connect(address, workers)
        remote = ray.remote(num_cpus=1)(_RayWorker)
        n = max(1, min(workers, int(ray.cluster_resources().get("CPU", workers))))
        self.workers = [remote.remote(setup, state_fn, state_args) for _ in range(n)]

    def map(self, fn, tasks, shared=(), done=None):
        ray = self.ray
        refs = tuple(ray.put(x) for x in shared)
        futures = [
            self.workers[i % len(self.workers)].call.remote(fn, *refs, *task)
            for i, task in enumerate(tasks)
        ]
        pending = list(futures)
        while done is not None and pending:
            finished, pending = ray.wait(pending, num_returns=1)
            done(len(finished))
        return ray.get(futures)

    def close(self) -> None:
        for w in self.workers:
            self.ray.kill(w)
        self.workers = []


def make_pool(
    workers: int,
    ray_address: str | None = None,
    setup: Callable | None = None,
    state_fn: Callable = dict,
    state_args: tuple = (),
) -> Pool:
    """Ray when an address is given; else in-process for one worker, spawned processes
    otherwise."""
    if ray_address:
        return RayPool(workers, ray_address, setup, state_fn, state_args)
    if workers <= 1:
        return InProcess(state_fn, state_args)
    return Processes(workers, setup, state_fn, state_args)
