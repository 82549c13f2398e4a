"""Run folders never lose work: a refused resume touches nothing and names the field, a resume
needs only ``--out``, a larger ``--episodes`` extends a run (equal to training that long from the
start for MP), an existing run is not overwritten without ``--force``, and ``evaluate --run``
refuses flags that contradict the run."""

from __future__ import annotations

import json

import pytest
import torch
from safetensors.torch import load_file

from safe_rmm.cli import main

TINY = [
    "--set",
    "scenario.episode_time=3",
    "--set",
    "scenario.n_cavs=2",
    "--set",
    "train.checkpoint_every=2",
    "--set",
    "train.epochs=1",
    "--set",
    "train.validate_every=2",
    "--set",
    "train.validate_episodes=1",
    "--set",
    "train.hidden=16",
    "--no-progress",
]


def _train(out, episodes, *extra):
    return main(
        [
            "train",
            "--method",
            "mp",
            "--scenario",
            "highway",
            "--episodes",
            str(episodes),
            "--workers",
            "1",
            "--seed",
            "0",
            "--out",
            str(out),
            *TINY,
            *extra,
        ]
    )


def _snapshot(folder):
    return {
        str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()
    }


@pytest.fixture(scope="module")
def run4(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "r4"
    assert _train(out, 4) == 0
    return out


def test_refused_resumes_touch_nothing_and_name_the_field(run4, capsys):
    before = _snapshot(run4)
    cases = [
        (
            ["--scenario", "intersection"],
            "--scenario: the run in",
            "has 'highway', this command gives 'intersection'",
        ),
        (["--method", "mcp"], "--method: the run in", "has 'mp', this command gives 'mcp'"),
        (["--seed", "3"], "--seed: the run in", "has 0, this command gives 3"),
        (
            ["--set", "train.lr_actor=0.01"],
            "train.lr_actor: the run has 0.002",
            "this command gives 0.01",
        ),
        (
            ["--episodes", "2"],
            "train.episodes: the run has 4, this command gives 2",
            "extended, not shortened",
        ),
    ]
    for extra, *messages in cases:
        assert main(["train", "--out", str(run4), "--resume", "--no-progress", *extra]) == 2
        err = capsys.readouterr().err
        assert all(m in err for m in messages), err
    assert _snapshot(run4) == before


def test_resume_needs_only_out_and_a_finished_run_is_already_complete(run4, capsys):
    before = (run4 / "log.jsonl").read_text()
    assert main(["train", "--out", str(run4), "--resume", "--no-progress"]) == 0
    assert "already complete (4 of 4 episodes)" in capsys.readouterr().out
    assert (run4 / "log.jsonl").read_text() == before


def test_an_existing_run_is_not_overwritten_without_force(run4, tmp_path, capsys):
    before = _snapshot(run4)
    assert _train(run4, 4) == 2
    err = capsys.readouterr().err
    assert "already holds a training run" in err and "--force" in err
    assert _snapshot(run4) == before
    other = tmp_path / "copy"
    other.mkdir()
    for name, data in before.items():
        (other / name).parent.mkdir(parents=True, exist_ok=True)
        (other / name).write_bytes(data)
    (other / "notes.txt").write_text("mine")
    assert _train(other, 2, "--force") == 0
    assert len((other / "log.jsonl").read_text().splitlines()) == 2
    rows = (other / "validation.csv").read_text().splitlines()
    assert [r.split(",")[0] for r in rows] == ["episode", "0", "2"]  # the old rows are gone
    assert len(list((other / "tb").iterdir())) == 1  # only the new TensorBoard file
    assert (other / "notes.txt").read_text() == "mine"  # not a run file: left alone


def test_a_larger_episodes_extends_the_run_like_training_that_long(run4, tmp_path):
    ext = tmp_path / "ext"
    ext.mkdir()
    for name, data in _snapshot(run4).items():
        (ext / name).parent.mkdir(parents=True, exist_ok=True)
        (ext / name).write_bytes(data)
    assert main(["train", "--out", str(ext), "--resume", "--episodes", "6", "--no-progress"]) == 0
    full = tmp_path / "full"
    assert _train(full, 6) == 0
    rows = lambda f: [json.loads(x) for x in (f / "log.jsonl").read_text().splitlines()]  # noqa: E731
    assert rows(ext) == rows(full) and len(rows(full)) == 6
    a = load_file(str(ext / "checkpoints" / "ckpt_000006.safetensors"))
    b = load_file(str(full / "checkpoints" / "ckpt_000006.safetensors"))
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    assert json.loads((ext / "config.json").read_text())["config"]["train"]["episodes"] == 6


def test_evaluate_run_refuses_contradicting_flags(run4, tmp_path, capsys):
    cases = [
        (["--scenario", "intersection"], "--scenario intersection: contradicts the run's"),
        (["--controller", "robust_mpc"], "contradicts the run's (method mp) 'pid'"),
        (["--method", "safe_rmm"], "--method safe_rmm: contradicts the run's 'mp'"),
        (["--policy", "random"], "--policy random: contradicts"),
    ]
    for extra, message in cases:
        assert (
            main(
                [
                    "evaluate",
                    "--run",
                    str(run4),
                    "--episodes",
                    "1",
                    "--out",
                    str(tmp_path / "e"),
                    "--no-progress",
                    *extra,
                ]
            )
            == 2
        )
        assert message in capsys.readouterr().err
    assert not (tmp_path / "e").exists()


def _copy_with_q_epochs(run4, dest, q_epochs):
    """A copy of ``run4`` whose config.json carries ``train.q_epochs`` (retired; the runs saved
    before its removal carry 4)."""
    for name, data in _snapshot(run4).items():
        (dest / name).parent.mkdir(parents=True, exist_ok=True)
        (dest / name).write_bytes(data)
    record = json.loads((dest / "config.json").read_text())
    record["config"]["train"]["q_epochs"] = q_epochs
    (dest / "config.json").write_text(json.dumps(record))
    return dest


def test_a_run_saved_with_the_retired_q_epochs_resumes_and_another_value_is_refused(
    run4, tmp_path, capsys
):
    saved = _copy_with_q_epochs(run4, tmp_path / "saved", 4)
    assert main(["train", "--out", str(saved), "--resume", "--episodes", "6", "--no-progress"]) == 0
    captured = capsys.readouterr()
    assert "q_epochs" not in captured.out + captured.err
    assert len((saved / "log.jsonl").read_text().splitlines()) == 6  # resumed from episode 4
    bad = _copy_with_q_epochs(run4, tmp_path / "bad", 5)
    before = _snapshot(bad)
    assert main(["train", "--out", str(bad), "--resume", "--episodes", "6", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "train.q_epochs was removed because nothing read it" in err, err
    assert _snapshot(bad) == before
