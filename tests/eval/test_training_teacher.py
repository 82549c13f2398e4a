"""``train.imitate`` in a driving run: the scripted teacher it names, refused when unknown
before the run folder is touched, and a short coordinated run that starts as first_come."""

from __future__ import annotations

import json

import pytest

from safe_rmm.config import ConfigError
from safe_rmm.eval.training import method_config, teacher, train

SETS = ["planner.action_set=coordinated", "train.workers=1", "train.validate_every=0"]


def test_an_unknown_teacher_is_refused_naming_the_field(tmp_path):
    cfg = method_config("safe_mm", "intersection", sets=[*SETS, "train.imitate=nope"])
    with pytest.raises(ConfigError, match="train.imitate: unknown teacher 'nope'"):
        train("safe_mm", cfg, 0, tmp_path / "run")
    assert not (tmp_path / "run").exists()
    assert teacher(method_config("safe_mm", "intersection")) is None


def test_a_run_imitates_first_come_before_its_first_update(tmp_path):
    sets = [*SETS, "train.episodes=2", "train.episodes_per_update=2", "train.checkpoint_every=2"]
    sets += ["train.imitate=first_come", "train.imitate_episodes=2", "scenario.episode_time=4"]
    cfg = method_config("safe_mm", "intersection", sets=sets)
    train("safe_mm", cfg, 0, tmp_path / "run", progress=False)
    record = json.loads((tmp_path / "run" / "imitation.json").read_text())
    assert record["teacher"] == "first_come" and record["imitation_rows"] > 0
    assert record["imitation_accuracy"] > 0.5
