"""``--backend sumo`` on the evaluate and train commands; the result cells name the backend."""

from __future__ import annotations

import json

from safe_rmm.cli import main


def test_evaluate_with_sumo_writes_the_backend(tmp_path):
    out = tmp_path / "eval"
    common = [
        "evaluate",
        "--scenario",
        "intersection",
        "--controller",
        "simple",
        "--noise",
        "rand",
        "--episodes",
        "2",
        "--no-progress",
        "--set",
        "scenario.episode_time=3",
    ]
    assert main(common + ["--backend", "sumo", "--out", str(out)]) == 0
    data = json.loads((out / "results.json").read_text())
    assert data["config"]["env"]["backend"] == "sumo"
    assert [c["backend"] for c in data["cells"]] == ["sumo"]
    builtin = tmp_path / "builtin"
    assert main(common + ["--out", str(builtin)]) == 0
    cell = json.loads((builtin / "results.json").read_text())["cells"][0]
    assert cell["backend"] == "builtin"
    assert cell["episode_seeds"] == data["cells"][0]["episode_seeds"]


def test_train_with_sumo_then_evaluate_the_run(tmp_path):
    run = tmp_path / "run"
    assert (
        main(
            [
                "train",
                "--backend",
                "sumo",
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
    record = json.loads((run / "config.json").read_text())
    assert record["config"]["env"]["backend"] == "sumo"
    out = tmp_path / "eval"
    assert (
        main(["evaluate", "--run", str(run), "--episodes", "1", "--out", str(out), "--no-progress"])
        == 0
    )  # the run's backend by default
    assert json.loads((out / "results.json").read_text())["cells"][0]["backend"] == "sumo"
