"""A SIGTERM to ``safe-rmm reproduce``'s own process (as ``kill PID`` or a scheduler sends it)
while its training runs go in worker processes: the workers get it too and stop at a safe point
with a checkpoint, none of them is left running, the command says how to continue and exits
128 + 15, and the same command then finishes every run."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from safe_rmm.cli import main

EPISODES = 40
ARGS = [
    "reproduce",
    "--scenario",
    "highway",
    "--method",
    "safe_mm",
    "--seeds",
    "2",
    "--workers",
    "2",
    "--train-episodes",
    str(EPISODES),
    "--episodes",
    "1",
    "--no-gifs",
    "--no-progress",
    "--set",
    "scenario.episode_time=3",
    "--set",
    "scenario.n_cavs=2",
    "--set",
    "train.epochs=1",
    "--set",
    "train.hidden=16",
    "--set",
    "train.validate_every=0",
]


def _children(pid: int) -> list[int]:
    out = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = open(f"/proc/{entry}/stat").read().rsplit(")", 1)[1].split()
            except (FileNotFoundError, ProcessLookupError):
                continue
            if int(stat[1]) == pid:
                out.append(int(entry))
    return out


def _alive(pid: int) -> bool:
    try:
        return open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def _rows(run) -> int:
    log = run / "log.jsonl"
    return len(log.read_text().splitlines()) if log.exists() else 0


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_sigterm_stops_the_workers_runs_at_a_checkpoint_and_the_same_command_continues(tmp_path):
    out = tmp_path / "rq"
    argv = [*ARGS, "--out", str(out)]
    code = f"import sys; from safe_rmm.cli import main; sys.exit(main({argv!r}))"
    proc = subprocess.Popen(
        [sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    runs = [out / "runs" / "highway" / "safe_mm" / f"seed{k}" for k in range(2)]
    deadline = time.time() + 300
    while not all(_rows(r) >= 2 for r in runs):
        assert proc.poll() is None and time.time() < deadline, proc.communicate()
        time.sleep(0.05)
    workers = [p for p in _children(proc.pid) if "spawn_main" in open(f"/proc/{p}/cmdline").read()]
    assert len(workers) == 2
    try:
        _stop_and_check(proc, workers, runs, out)
    finally:  # a failure leaves no process behind
        for pid in [proc.pid, *workers]:
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
    assert main(argv) == 0
    assert all(_rows(r) == EPISODES for r in runs)
    assert (out / "results.json").exists()


def _stop_and_check(proc, workers: list[int], runs: list, out) -> None:
    """SIGTERM to the command's own process; what must hold once it has exited."""
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert "SIGTERM: stopped; finished training runs" in err
    assert f"Continue with the same command (safe-rmm reproduce --out {out}" in err
    assert "Traceback" not in err
    end = time.time() + 30
    while any(_alive(p) for p in workers) and time.time() < end:
        time.sleep(0.1)
    assert not any(_alive(p) for p in workers)  # no orphan goes on training
    for run in runs:
        assert 2 <= _rows(run) < EPISODES
        newest = max((run / "checkpoints").glob("ckpt_*.json"))
        assert json.loads(newest.read_text())["episode"] == _rows(run)  # saved where it stopped
