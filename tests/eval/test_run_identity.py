"""A saved run keeps its identity when config fields are added: the run key its checkpoints
carry and the fingerprint reproduce keys its cells on, for the config of a Safe-RMM run saved
at 049c2b2 (``data/run_config_049c2b2.json``), are the values that commit computed. A new field
that changes them must join its section's ``LATER_FIELDS`` (eval.training.LATER); otherwise
every run saved before it is refused on load ("checkpoint belongs to a different run
configuration"), as happened when the ``adv_policy`` noise fields were added."""

from __future__ import annotations

import json
from pathlib import Path
from typing import get_args

from safe_rmm.config import validate
from safe_rmm.eval.run_folder import upgraded
from safe_rmm.eval.training import LATER, fingerprint, run_key, without_later
from safe_rmm.settings import Config

SAVED = json.loads((Path(__file__).parent / "data" / "run_config_049c2b2.json").read_text())
RUN_KEY, FINGERPRINT = "b58476214b99190e", "bf26fcf036ef4392"  # computed at 049c2b2


def _cfg(data: dict):
    return validate(Config, upgraded(data))


def test_a_run_saved_before_later_fields_keeps_its_run_key_and_fingerprint():
    cfg = _cfg(SAVED["config"])
    assert run_key(SAVED["method"], SAVED["seed"], cfg) == RUN_KEY
    assert fingerprint(SAVED["method"], SAVED["seed"], cfg) == FINGERPRINT


def test_a_later_field_away_from_its_default_changes_the_identity():
    """The negative control: the later fields are left out only at their defaults."""
    for section, (model, names) in LATER.items():
        for name in names:
            data = json.loads(json.dumps(SAVED["config"]))
            field = model.model_fields[name]
            data.setdefault(section, {})[name] = _other(field.default, field.annotation)
            assert run_key(SAVED["method"], SAVED["seed"], _cfg(data)) != RUN_KEY, name


def _other(default, annotation):
    """A valid value other than ``default`` (another choice of a Literal, one more, halved, or
    1 for a zero)."""
    if isinstance(default, bool):
        return not default
    if isinstance(default, str):  # a Literal's other choice, or any other text
        return next((c for c in get_args(annotation) if c != default), default + "x")
    if isinstance(default, int):
        return default + 1
    return default / 2 if default else 1.0


def test_without_later_drops_only_defaults():
    cfg = _cfg(SAVED["config"])
    full = cfg.model_dump(mode="json")
    kept = without_later(cfg.model_dump(mode="json"))
    for section, (_, names) in LATER.items():
        assert all(name not in kept[section] for name in names)
        assert {k: v for k, v in full[section].items() if k not in names} == kept[section]
