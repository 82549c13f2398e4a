"""Checkpoints: round trip, refusal of corrupt or foreign files, resume after SIGKILL."""

import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest
import torch
from safetensors.torch import load_file

from safe_rmm.marl import checkpoint
from safe_rmm.marl.checkpoint import CheckpointError

SCRIPT = textwrap.dedent("""
    import sys
    from safe_rmm.env.observation import n_features, noise_scale
    from safe_rmm.eval.envspec import EnvSpec
    from safe_rmm.marl.config import TrainConfig
    from safe_rmm.marl.run import TrainingRun
    from safe_rmm.settings import load_config

    if __name__ == "__main__":
        cfg = load_config("highway", sets=["scenario.n_cavs=2", "scenario.episode_time=6"])
        spec = EnvSpec(cfg, "none", "simple")
        env = spec()
        dims = (n_features(cfg.observation), env.state_space.shape[0], env.n_actions)
        tc = TrainConfig(episodes=12, episodes_per_update=2, workers=1, checkpoint_every=4,
                         kappa_max=0.5, reg_weight=0.1, epochs=2, hidden=32,
                         validate_every=4, validate_episodes=2)
        run = TrainingRun(tc, spec, sys.argv[1], 7, dims, noise_scale(cfg.observation),
                          "fp-test", {"manifest.json": {"seed": 7}}, progress=False)
        if len(sys.argv) > 3:   # slow down each update so the parent can kill us mid-run
            import time
            orig = run.learner.update
            def slow(*a, **k):
                time.sleep(float(sys.argv[3]))
                return orig(*a, **k)
            run.learner.update = slow
        run.run(resume=sys.argv[2] == "resume")
""")


def _run(script, out, mode, delay=None):
    args = [sys.executable, str(script), str(out), mode] + ([str(delay)] if delay else [])
    return subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


def _tensors(folder, episode):
    return load_file(str(folder / "checkpoints" / f"ckpt_{episode:06d}.safetensors"))


def test_round_trip_and_refusals(tmp_path):
    t = {"a.weight": torch.randn(3, 4), "b": torch.arange(5)}
    js = checkpoint.save(tmp_path, 10, t, {"fingerprint": "fp"}, keep=2)
    got, rec = checkpoint.load(js, "fp")
    assert rec["episode"] == 10 and all(torch.equal(t[k], got[k]) for k in t)
    with pytest.raises(CheckpointError, match="different run"):
        checkpoint.load(js, "other")
    st = js.with_suffix(".safetensors")
    raw = bytearray(st.read_bytes())
    raw[-1] ^= 0xFF
    st.write_bytes(bytes(raw))
    with pytest.raises(CheckpointError, match="sha256"):
        checkpoint.load(js, "fp")
    js.write_text("{not json")
    with pytest.raises(CheckpointError, match="unreadable"):
        checkpoint.load(js, "fp")


def test_keeps_last_and_falls_back_to_older_good(tmp_path):
    for ep in (2, 4, 6, 8):
        checkpoint.save(
            tmp_path, ep, {"x": torch.full((2,), float(ep))}, {"fingerprint": "f"}, keep=3
        )
    assert sorted(p.name for p in tmp_path.glob("*.json")) == [
        "ckpt_000004.json",
        "ckpt_000006.json",
        "ckpt_000008.json",
    ]
    (tmp_path / "ckpt_000008.safetensors").write_bytes(b"garbage")
    tensors, rec = checkpoint.latest_good(tmp_path, "f")
    assert rec["episode"] == 6 and float(tensors["x"][0]) == 6.0
    for p in tmp_path.glob("*.safetensors"):
        p.write_bytes(b"garbage")
    with pytest.raises(CheckpointError, match="no usable checkpoint"):
        checkpoint.latest_good(tmp_path, "f")


def test_resume_after_sigkill_equals_uninterrupted_run(tmp_path):
    script = tmp_path / "train.py"
    script.write_text(SCRIPT)
    full, cut = tmp_path / "full", tmp_path / "cut"
    p = _run(script, full, "fresh")
    assert p.wait(300) == 0, p.stderr.read().decode()[-2000:]
    k = _run(script, cut, "fresh", delay=0.4)
    deadline = time.time() + 240
    while not (cut / "checkpoints" / "ckpt_000004.json").exists():
        assert k.poll() is None and time.time() < deadline, "run ended before a checkpoint"
        time.sleep(0.05)
    time.sleep(0.5)  # let it get past the checkpoint into the next updates
    os.kill(k.pid, signal.SIGKILL)
    k.wait()
    assert not (cut / "checkpoints" / "ckpt_000012.json").exists()
    r = _run(script, cut, "resume")
    assert r.wait(300) == 0, r.stderr.read().decode()[-2000:]
    a, b = _tensors(full, 12), _tensors(cut, 12)
    assert a.keys() == b.keys() and all(torch.equal(a[n], b[n]) for n in a)
    rows = lambda f: [json.loads(x) for x in (f / "log.jsonl").read_text().splitlines()]  # noqa: E731
    assert rows(full) == rows(cut) and len(rows(full)) == 12
    val = lambda f: (f / "validation.csv").read_text()  # noqa: E731
    assert val(full) == val(cut) and len(val(full).splitlines()) == 5  # header, 0, 4, 8, 12
    best = lambda f: json.loads((f / "checkpoints" / "best.json").read_text())  # noqa: E731
    assert best(full)["sha256"] == best(cut)["sha256"]
    assert len(list((cut / "checkpoints").glob("best_*.safetensors"))) == 1


def test_best_checkpoint_is_replaced_whole(tmp_path):
    for ep, x in ((4, 1.0), (8, 2.0)):
        checkpoint.save_best(tmp_path, ep, {"x": torch.full((2,), x)}, {"fingerprint": "f"})
    tensors, rec = checkpoint.best(tmp_path, "f")
    assert rec["episode"] == 8 and float(tensors["x"][0]) == 2.0
    assert [p.name for p in tmp_path.glob("best_*")] == ["best_000008.safetensors"]
    assert checkpoint.best(tmp_path / "none", "f") is None
    (tmp_path / "best_000008.safetensors").write_bytes(b"garbage")
    with pytest.raises(CheckpointError, match="sha256"):
        checkpoint.best(tmp_path, "f")
