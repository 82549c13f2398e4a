"""bench/ablation.py's ``--out`` folder: its cached runs and cells are read back only for the
settings they were made with."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
from ablation import check_out  # noqa: E402


def _args(out: Path, **changes) -> argparse.Namespace:
    base = dict(scenario="intersection", method="safe_mm", episodes=40, set=[])
    base.update(eval_episodes=20, eval_seed=0, out=str(out))
    return argparse.Namespace(**{**base, **changes})


def test_the_same_settings_read_the_folder_back(tmp_path):
    check_out(_args(tmp_path))
    check_out(_args(tmp_path))
    assert (tmp_path / "settings.json").exists()


@pytest.mark.parametrize(
    "change",
    [{"set": ["planner.action_set=coordinated"]}, {"episodes": 80}, {"scenario": "highway"}],
)
def test_other_settings_are_refused_naming_them(tmp_path, change):
    check_out(_args(tmp_path))
    with pytest.raises(SystemExit, match=next(iter(change))):
        check_out(_args(tmp_path, **change))
