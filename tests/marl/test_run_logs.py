"""The logs of a training run's folder (marl/run_logs.py): rows appended to log.jsonl, log.csv,
validation.csv and TensorBoard, and cut back to a checkpoint's episode on resume."""

from __future__ import annotations

import csv
import json

import pytest

from safe_rmm.marl.run_logs import (
    LOG_FIELDS,
    VALIDATION_FIELDS,
    append_log,
    append_validation,
    truncate_logs,
)


class Writer:
    """Stands in for TensorBoard's SummaryWriter: the (tag, value, step) of every scalar."""

    def __init__(self) -> None:
        self.scalars: list[tuple[str, float, int]] = []

    def add_scalar(self, tag: str, value: float, step: int) -> None:
        self.scalars.append((tag, value, step))


def _rows(first: int, n: int) -> list[dict]:
    """``n`` episode rows from episode ``first``, with a diagnostic that log.csv does not keep."""
    return [
        {
            "episode": e,
            "seed": 100 + e,
            "return": 1.0 * e,
            "efficiency_return": 0.5 * e,
            "diag": [e],
        }
        for e in range(first, first + n)
    ]


def _csv(path) -> list[dict]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _folder(tmp_path, episodes: int = 6, per_update: int = 3):
    """A run folder with ``episodes`` logged episodes and a validation every 2 episodes."""
    writer = Writer()
    for first in range(0, episodes, per_update):
        append_log(tmp_path, _rows(first, per_update), writer, {"value_loss": 0.1 * first})
    for e in range(0, episodes + 1, 2):
        row = dict.fromkeys(VALIDATION_FIELDS, 0.0) | {"episode": e, "best": e == 2}
        append_validation(tmp_path, row)
    return writer


def test_append_log_writes_every_row_and_the_scalar_columns(tmp_path):
    writer = _folder(tmp_path)
    lines = (tmp_path / "log.jsonl").read_text().splitlines()
    assert [json.loads(ln) for ln in lines] == _rows(0, 6)  # the whole rows, diagnostics too
    text = (tmp_path / "log.csv").read_text().splitlines()
    assert text[0] == ",".join(LOG_FIELDS) and text.count(text[0]) == 1  # one header
    rows = _csv(tmp_path / "log.csv")
    assert [r["episode"] for r in rows] == [str(e) for e in range(6)]
    assert rows[4]["efficiency_return"] == "2.0" and rows[4]["collisions"] == ""
    assert "diag" not in rows[0]
    train = [s for s in writer.scalars if s[0].startswith("train/")]
    assert ("train/efficiency_return", 2.0, 4) in train and len(train) == 6 * 2
    assert [s for s in writer.scalars if s[0].startswith("update/")] == [
        ("update/value_loss", 0.0, 0),
        ("update/value_loss", pytest.approx(0.3), 3),  # at the update's first episode
    ]


def test_append_validation_writes_its_fields_only(tmp_path):
    _folder(tmp_path)
    rows = _csv(tmp_path / "validation.csv")
    assert list(rows[0]) == list(VALIDATION_FIELDS)
    assert [(r["episode"], r["best"]) for r in rows] == [
        ("0", "False"),
        ("2", "True"),
        ("4", "False"),
        ("6", "False"),
    ]
    with pytest.raises(ValueError):  # a field the file does not have is refused
        append_validation(tmp_path, {"episode": 8, "kappa": 1.0})


def test_truncate_logs_keeps_the_episodes_of_the_checkpoint(tmp_path):
    _folder(tmp_path)
    before = {n: (tmp_path / n).read_text() for n in ("log.jsonl", "log.csv", "validation.csv")}
    truncate_logs(tmp_path, 6)  # negative control: the checkpoint of the last episode
    assert {n: (tmp_path / n).read_text() for n in before} == before
    truncate_logs(tmp_path, 4)
    assert [json.loads(ln)["episode"] for ln in (tmp_path / "log.jsonl").open()] == [0, 1, 2, 3]
    assert [r["episode"] for r in _csv(tmp_path / "log.csv")] == ["0", "1", "2", "3"]
    # validations up to the checkpoint's episode stay (that at 4 played the policy of episode 4)
    assert [r["episode"] for r in _csv(tmp_path / "validation.csv")] == ["0", "2", "4"]
    truncate_logs(tmp_path, 0)
    assert (tmp_path / "log.jsonl").read_text() == ""
    assert (tmp_path / "log.csv").read_text().splitlines() == [",".join(LOG_FIELDS)]
    assert [r["episode"] for r in _csv(tmp_path / "validation.csv")] == ["0"]


def test_truncate_logs_of_an_empty_folder_writes_nothing(tmp_path):
    truncate_logs(tmp_path, 3)
    assert list(tmp_path.iterdir()) == []
