"""``evaluate`` accepts the dense scenario and the coordinated set; cells record both."""

import json

from safe_rmm.cli import main


def test_evaluate_first_come_on_the_dense_scenario(tmp_path):
    assert (
        main(
            [
                "evaluate",
                "--scenario",
                "intersection_dense",
                "--policy",
                "first_come",
                "--controller",
                "robust_mpc",
                "--episodes",
                "1",
                "--out",
                str(tmp_path),
                "--no-progress",
                "--set",
                "planner.action_set=coordinated",
                "--set",
                "scenario.episode_time=1",
                "--set",
                "scenario.n_cavs=6",
            ]
        )
        == 0
    )
    res = json.loads((tmp_path / "results.json").read_text())
    cell = res["cells"][0]
    assert cell["scenario"] == "intersection_dense" and cell["action_set"] == "coordinated"
    assert res["config"]["planner"]["action_set"] == "coordinated"
    assert res["config"]["observation"]["conflict_features"] is True


def test_cells_record_the_paper_set_by_default(tmp_path):
    assert (
        main(
            [
                "evaluate",
                "--scenario",
                "intersection",
                "--episodes",
                "1",
                "--out",
                str(tmp_path),
                "--no-progress",
                "--set",
                "scenario.episode_time=1",
            ]
        )
        == 0
    )
    cell = json.loads((tmp_path / "results.json").read_text())["cells"][0]
    assert cell["action_set"] == "paper"
