"""Retired train fields (``marl.config.RETIRED_FIELDS``): gone from :class:`TrainConfig`, a
saved value equal to the retired one is dropped, any other is refused naming the field, and the
generic trainer's fingerprint hashes them back at their retired values and leaves the later
fields out at their defaults (its pins)."""

from __future__ import annotations

import pytest
from pydantic import ValidationError
from slot_env import SlotSpec

from safe_rmm.marl import generic
from safe_rmm.marl.config import RETIRED_FIELDS, TrainConfig, with_retired, without_retired

# generic.fingerprint(SlotSpec(3), 0, 0.99, cfg) since it leaves the later fields at their
# defaults out (train.imitate); at 1dd72cf, when q_epochs (4) was a field: 8531a4f5d4c957b9 and
# e5ae5f5149639c47
PINS = {
    "defaults": ("29911c2dbc5471b6", {}),
    "small": ("438071d2e7ead3a0", {"episodes": 4, "episodes_per_update": 2, "workers": 1}),
}


def test_the_retired_fields_are_gone_and_q_epochs_is_one_of_them():
    assert RETIRED_FIELDS == {"q_epochs": 4}
    assert not RETIRED_FIELDS.keys() & TrainConfig.model_fields.keys()
    assert not RETIRED_FIELDS.keys() & TrainConfig().model_dump().keys()


def test_the_retired_value_is_dropped_silently():
    assert TrainConfig(q_epochs=4) == TrainConfig()
    assert TrainConfig.model_validate({"q_epochs": 4, "epochs": 3}) == TrainConfig(epochs=3)


@pytest.mark.parametrize("value", [5, 1, "4"])
def test_another_value_is_refused_naming_the_field(value):
    with pytest.raises(ValidationError, match=r"train\.q_epochs was removed because nothing read"):
        TrainConfig(q_epochs=value)


def test_without_retired_keeps_other_values_and_fields():
    assert without_retired({"q_epochs": 4, "epochs": 3}) == {"epochs": 3}
    assert without_retired({"q_epochs": 5, "epochs": 3}) == {"q_epochs": 5, "epochs": 3}
    assert with_retired({"epochs": 3}) == {"epochs": 3, "q_epochs": 4}


@pytest.mark.parametrize("name", sorted(PINS))
def test_the_generic_fingerprint_is_the_one_before_the_removal(name, monkeypatch):
    pin, fields = PINS[name]
    cfg = TrainConfig(**fields)
    assert generic.fingerprint(SlotSpec(3), 0, 0.99, cfg) == pin
    # negative control: without the retired fields hashed back the identity changes
    monkeypatch.setattr(generic, "with_retired", dict)
    assert generic.fingerprint(SlotSpec(3), 0, 0.99, cfg) != pin


def test_a_later_field_counts_in_the_generic_fingerprint_only_away_from_its_default():
    base = generic.fingerprint(SlotSpec(3), 0, 0.99, TrainConfig())
    assert generic.fingerprint(SlotSpec(3), 0, 0.99, TrainConfig(imitate_episodes=32)) == base
    assert generic.fingerprint(SlotSpec(3), 0, 0.99, TrainConfig(imitate_episodes=8)) != base
    assert generic.fingerprint(SlotSpec(3), 0, 0.99, TrainConfig(kl_init=0.1)) != base
