"""Smoke tests of every CLI command with tiny budgets (the real entry point, in-process)."""

import json

import imageio.v3 as iio
import pytest

from safe_rmm.cli import main


def test_render_writes_a_gif(tmp_path):
    out = tmp_path / "ep.gif"
    assert (
        main(
            [
                "render",
                "--scenario",
                "highway",
                "--noise",
                "err_v",
                "--seed",
                "3",
                "--out",
                str(out),
                "--set",
                "scenario.episode_time=2",
            ]
        )
        == 0
    )
    frames = iio.imread(out)
    assert frames.ndim == 4 and frames.shape[0] == 11  # reset + 10 decisions of 0.2 s


def test_evaluate_scripted_with_robust_mpc_writes_cells(tmp_path):
    assert (
        main(
            [
                "evaluate",
                "--scenario",
                "highway",
                "--policy",
                "random",
                "--controller",
                "robust_mpc",
                "--noise",
                "all",
                "--episodes",
                "2",
                "--seed",
                "1",
                "--out",
                str(tmp_path),
                "--no-progress",
                "--set",
                "scenario.episode_time=3",
            ]
        )
        == 0
    )
    res = json.loads((tmp_path / "results.json").read_text())
    assert [c["noise"] for c in res["cells"]] == ["none", "rand", "err_v", "err_t"]
    seeds = {tuple(c["episode_seeds"]) for c in res["cells"]}
    assert len(seeds) == 1  # paired: the same episode seeds in every cell
    cell = res["cells"][0]
    for key in (
        "scenario",
        "noise",
        "policy",
        "controller",
        "backend",
        "episodes",
        "collision_episodes",
        "collision_events",
        "efficiency_return_mean",
        "success_rate",
        "fallback_rate",
        "min_true_barrier",
        "episode_seeds",
    ):
        assert key in cell
    assert res["config"]["scenario"]["episode_time"] == 3
    assert "git_commit" in res["versions"]


def test_bad_setting_names_the_field(tmp_path, capsys):
    assert (
        main(["evaluate", "--out", str(tmp_path), "--set", "scenario.hdv_speed_range=[9,7]"]) == 2
    )
    assert "scenario.hdv_speed_range" in capsys.readouterr().err


def test_train_then_evaluate_run_and_resume(tmp_path):
    run = tmp_path / "run"
    args = [
        "train",
        "--method",
        "mp",
        "--scenario",
        "highway",
        "--episodes",
        "4",
        "--workers",
        "1",
        "--seed",
        "0",
        "--out",
        str(run),
        "--no-progress",
        "--set",
        "scenario.episode_time=3",
        "--set",
        "train.checkpoint_every=2",
        "--set",
        "train.epochs=1",
        "--set",
        "train.validate_every=2",
        "--set",
        "train.validate_episodes=2",
    ]
    assert main(args) == 0
    rows = (run / "log.jsonl").read_text().splitlines()
    assert len(rows) == 4 and (run / "manifest.json").exists()
    assert sorted(p.name for p in (run / "checkpoints").glob("*.json")) == [
        "best.json",
        "ckpt_000002.json",
        "ckpt_000004.json",
    ]
    validations = (run / "validation.csv").read_text().splitlines()
    assert [v.split(",")[0] for v in validations] == ["episode", "0", "2", "4"]
    assert main(args + ["--resume"]) == 0  # already finished: nothing more to do
    assert len((run / "log.jsonl").read_text().splitlines()) == 4
    out = tmp_path / "eval"
    assert (
        main(["evaluate", "--run", str(run), "--episodes", "2", "--out", str(out), "--no-progress"])
        == 0
    )
    cell = json.loads((out / "results.json").read_text())["cells"][0]
    assert cell["method"] == "mp" and cell["controller"] == "pid"
    best = json.loads((run / "checkpoints" / "best.json").read_text())["episode"]
    assert cell["checkpoint"] == f"best@{best}"
    assert (
        main(
            [
                "evaluate",
                "--run",
                str(run),
                "--checkpoint",
                "last",
                "--episodes",
                "2",
                "--out",
                str(out),
                "--no-progress",
            ]
        )
        == 0
    )
    assert json.loads((out / "results.json").read_text())["cells"][0]["checkpoint"] == "last@4"


def test_corrupt_checkpoint_is_refused(tmp_path, capsys):
    run = tmp_path / "run"
    assert (
        main(
            [
                "train",
                "--method",
                "mp",
                "--scenario",
                "highway",
                "--episodes",
                "2",
                "--workers",
                "1",
                "--out",
                str(run),
                "--no-progress",
                "--set",
                "scenario.episode_time=2",
                "--set",
                "train.checkpoint_every=2",
                "--set",
                "train.epochs=1",
            ]
        )
        == 0
    )
    for st in (run / "checkpoints").glob("*.safetensors"):
        st.write_bytes(st.read_bytes()[:-7] + b"garbage")
    assert (
        main(
            [
                "evaluate",
                "--run",
                str(run),
                "--episodes",
                "1",
                "--out",
                str(tmp_path / "e"),
                "--no-progress",
            ]
        )
        == 2
    )
    assert "sha256" in capsys.readouterr().err


@pytest.mark.parametrize("method", ["rule"])
def test_evaluate_rule_method(tmp_path, method):
    assert (
        main(
            [
                "evaluate",
                "--method",
                method,
                "--scenario",
                "intersection",
                "--episodes",
                "1",
                "--out",
                str(tmp_path),
                "--no-progress",
                "--set",
                "scenario.episode_time=3",
            ]
        )
        == 0
    )
    cell = json.loads((tmp_path / "results.json").read_text())["cells"][0]
    assert cell["method"] == "rule" and cell["controller"] == "robust_mpc"
