"""``safe-rmm reproduce`` end to end with a tiny budget: every output, and a resumed second run
that trains and evaluates nothing again."""

import csv
import json

from safe_rmm.cli import main

ARGS = [
    "reproduce",
    "--quick",
    "--train-episodes",
    "2",
    "--episodes",
    "1",
    "--workers",
    "1",
    "--set",
    "scenario.episode_time=1",
    "--no-progress",
]


def test_reproduce_writes_everything_and_resumes(tmp_path, capsys):
    out = tmp_path / "rq"
    assert main([*ARGS, "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "Table I" in printed and "Safe-RMM" in printed
    cells = json.loads((out / "results.json").read_text())["cells"]
    got = {(c["scenario"], c["method"], c["noise"]) for c in cells}
    assert len(got) == len(cells) == 2 * 5 * 4
    assert all(c["episode_seeds"] == cells[0]["episode_seeds"] for c in cells)
    for name in (
        "table.md",
        "table.csv",
        "table.tex",
        "table_details.md",
        "table_pairs.md",
        "table_pairs.csv",
        "figures/training_intersection.png",
        "figures/training_highway.png",
        "figures/noise_comparison.png",
        "episodes/safe_rmm_intersection.gif",
        "episodes/rule_highway.gif",
        "reproduce.json",
        "timing.json",
    ):
        assert (out / name).stat().st_size > 0, name
    rows = list(csv.DictReader((out / "table.csv").open()))
    assert len(rows) == 40
    for run in (out / "runs").glob("*/*/seed0"):
        assert len((run / "log.jsonl").read_text().splitlines()) == 2

    before = json.loads((out / "timing.json").read_text())["parts"]
    stamp = {p: p.stat().st_mtime_ns for p in out.glob("cells/*/*.json")}
    assert main([*ARGS, "--out", str(out)]) == 0
    assert json.loads((out / "timing.json").read_text())["parts"] == before  # nothing redone
    assert {p: p.stat().st_mtime_ns for p in out.glob("cells/*/*.json")} == stamp
    again = json.loads((out / "results.json").read_text())["cells"]
    assert [c["efficiency_return_mean"] for c in again] == [
        c["efficiency_return_mean"] for c in cells
    ]
