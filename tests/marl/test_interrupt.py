"""A real SIGINT or SIGTERM to ``safe-rmm train`` (Safe-MM: rollouts through OSQP, which catches
SIGINT during a solve) stops it at a safe point with a checkpoint, prints how to resume and
exits 128 + signal; ``train --out R --resume`` then ends exactly where an uninterrupted run
does: nothing of an interrupted solve was kept."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time

import pytest
import torch
from safetensors.torch import load_file

from safe_rmm.cli import main

EPISODES = 16
ARGS = [
    "train",
    "--method",
    "safe_mm",
    "--scenario",
    "highway",
    "--episodes",
    str(EPISODES),
    "--workers",
    "1",
    "--seed",
    "0",
    "--no-progress",
    "--set",
    "scenario.episode_time=3",
    "--set",
    "scenario.n_cavs=2",
    "--set",
    "train.checkpoint_every=100",
    "--set",
    "train.epochs=1",
    "--set",
    "train.hidden=16",
    "--set",
    "train.validate_every=4",
    "--set",
    "train.validate_episodes=1",
]


def _rows(folder):
    return [json.loads(x) for x in (folder / "log.jsonl").read_text().splitlines()]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("ref") / "full"
    assert main([*ARGS, "--out", str(out)]) == 0
    return out


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_stops_training_with_a_checkpoint_and_resume_matches(tmp_path, reference, signum):
    cut = tmp_path / "cut"
    argv = [*ARGS, "--out", str(cut)]
    code = f"import sys; from safe_rmm.cli import main; sys.exit(main({argv!r}))"
    proc = subprocess.Popen(
        [sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    log, deadline = cut / "log.jsonl", time.time() + 300
    while not (log.exists() and len(log.read_text().splitlines()) >= 2):
        assert proc.poll() is None and time.time() < deadline, proc.communicate()
        time.sleep(0.02)
    proc.send_signal(signum)
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 128 + signum, (out, err)
    name = signal.Signals(signum).name
    assert f"{name}: stopped at episode" in err and f"of {EPISODES}; checkpoint written" in err
    assert f"safe-rmm train --out {cut} --resume" in err
    assert "Traceback" not in err
    done = len(_rows(cut))
    assert 2 <= done < EPISODES
    ckpts = sorted(p.name for p in (cut / "checkpoints").glob("ckpt_*.json"))
    assert ckpts == [f"ckpt_{done:06d}.json"]  # written on the signal (checkpoint_every=100)
    assert main(["train", "--out", str(cut), "--resume", "--no-progress"]) == 0
    assert _rows(cut) == _rows(reference)
    a = load_file(str(cut / "checkpoints" / f"ckpt_{EPISODES:06d}.safetensors"))
    b = load_file(str(reference / "checkpoints" / f"ckpt_{EPISODES:06d}.safetensors"))
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    assert (cut / "validation.csv").read_text() == (reference / "validation.csv").read_text()
