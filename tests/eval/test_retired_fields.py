"""A retired train field (``marl.config.RETIRED_FIELDS``, ``q_epochs``) in every way a config
arrives: a saved run carrying its retired value loads with its run key, fingerprint and cell
keys unchanged and resumes without a word about it; any other value is refused naming
``train.q_epochs``, from a config file, from ``--set`` and from a saved run."""

from __future__ import annotations

import json

import pytest

from safe_rmm.config import ConfigError, validate
from safe_rmm.eval import run_folder, training
from safe_rmm.eval.run_folder import check_resume, recorded, upgraded
from safe_rmm.eval.training import fingerprint, resolve_training, run_key
from safe_rmm.settings import Config, load_config

from .test_run_identity import FINGERPRINT, RUN_KEY, SAVED

REFUSED = r"train\.q_epochs was removed because nothing read it"


def _saved(q_epochs: int) -> dict:
    data = json.loads(json.dumps(SAVED))
    data["config"]["train"]["q_epochs"] = q_epochs
    return data


def test_the_saved_run_carries_the_retired_value():
    assert SAVED["config"]["train"]["q_epochs"] == 4  # what this file's tests rely on


def test_a_saved_run_with_the_retired_value_loads_and_keeps_its_identity(monkeypatch):
    cfg = validate(Config, upgraded(SAVED["config"]))
    assert "q_epochs" not in cfg.model_dump()["train"]
    assert "q_epochs" not in upgraded(SAVED["config"])["train"]
    assert validate(Config, SAVED["config"]) == cfg  # the validator drops it too
    assert run_key(SAVED["method"], SAVED["seed"], cfg) == RUN_KEY
    assert fingerprint(SAVED["method"], SAVED["seed"], cfg) == FINGERPRINT
    # negative control: without the retired fields hashed back, both identities change
    monkeypatch.setattr(training, "with_retired", dict)
    assert run_key(SAVED["method"], SAVED["seed"], cfg) != RUN_KEY
    assert fingerprint(SAVED["method"], SAVED["seed"], cfg) != FINGERPRINT


def test_resuming_a_saved_run_with_the_retired_value_says_nothing(monkeypatch):
    record = _saved(4)
    cfg = validate(Config, upgraded(record["config"]))
    check_resume(record, record["method"], record["seed"], cfg)
    # negative control: a saved config not upgraded would differ in train.q_epochs
    monkeypatch.setattr(run_folder, "without_retired", dict)
    with pytest.raises(ConfigError, match=r"train\.q_epochs: the run has 4"):
        check_resume(record, record["method"], record["seed"], cfg)


def test_a_saved_run_with_another_value_is_refused(tmp_path):
    record = _saved(5)
    (tmp_path / "config.json").write_text(json.dumps(record))
    with pytest.raises(ConfigError, match=REFUSED):
        resolve_training(tmp_path, None, None, None, resume=True)
    cfg = validate(Config, upgraded(SAVED["config"]))
    with pytest.raises(ConfigError, match=REFUSED):
        check_resume(recorded(tmp_path), record["method"], record["seed"], cfg)


@pytest.mark.parametrize(("value", "ok"), [(4, True), (5, False)])
def test_a_config_file_and_a_set(tmp_path, value, ok):
    path = tmp_path / "c.toml"
    path.write_text(f"[train]\nq_epochs = {value}\n")
    sources = [{"config_file": str(path)}, {"sets": [f"train.q_epochs={value}"]}]
    for source in sources:
        if ok:
            assert load_config("highway", **source) == load_config("highway")
        else:
            with pytest.raises(ConfigError, match=REFUSED):
                load_config("highway", **source)
