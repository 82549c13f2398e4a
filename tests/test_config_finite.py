"""Every numeric config field refuses NaN and +-inf with the field's name, from ``--set`` and
from a TOML file; a ``scenario.name`` that contradicts the scenario asked for is refused."""

from __future__ import annotations

import math
import typing

import pytest
from pydantic import BaseModel

from safe_rmm.config import ConfigError
from safe_rmm.settings import Config, load_config

SCENARIOS = ("intersection", "highway")


def _models(annotation) -> list[type[BaseModel]]:
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    return [m for a in typing.get_args(annotation) for m in _models(a)]


def _numeric(annotation) -> int | None:
    """0 for a scalar int/float field (optional or not), n for a tuple of n numbers, None
    for anything else."""
    if annotation in (int, float):
        return 0
    args = typing.get_args(annotation)
    if typing.get_origin(annotation) is tuple and args and all(a in (int, float) for a in args):
        return len(args)
    scalars = [a for a in args if a is not type(None)]
    if args and type(None) in args and len(scalars) == 1:
        return _numeric(scalars[0])
    return None


def numeric_fields(model, prefix: str = "") -> list[tuple[str, int]]:
    """(dotted path, tuple length or 0) of every numeric field below ``model``."""
    out = []
    for name, field in model.model_fields.items():
        inner = _models(field.annotation)
        if inner:
            for m in inner:
                out += numeric_fields(m, f"{prefix}{name}.")
        elif (n := _numeric(field.annotation)) is not None:
            out.append((f"{prefix}{name}", n))
    return out


def _scenario_fields(scenario: str) -> list[tuple[str, str, int]]:
    from safe_rmm.scenarios.highway import HighwayConfig
    from safe_rmm.scenarios.intersection import IntersectionConfig

    own = IntersectionConfig if scenario == "intersection" else HighwayConfig
    rest = [(p, n) for p, n in numeric_fields(Config) if not p.startswith("scenario.")]
    return [(scenario, p, n) for p, n in numeric_fields(own, "scenario.") + rest]


FIELDS = [f for s in SCENARIOS for f in _scenario_fields(s)]


def test_the_walk_finds_the_fields_of_every_section():
    paths = {p for _, p, _ in FIELDS}
    assert len(paths) > 120
    for section in Config.model_fields:
        assert any(p.startswith(section + ".") for p in paths), section
    assert {
        "robustness.epsilon",
        "barrier.epsilon",
        "noise.rand_bound",
        "env.decision_period",
        "train.episodes",
    } <= paths


@pytest.mark.parametrize(("scenario", "path", "n"), FIELDS, ids=[f"{s}:{p}" for s, p, _ in FIELDS])
def test_non_finite_is_refused_naming_the_field(scenario, path, n):
    for bad in ("nan", "inf", "-inf"):
        value = f"[{', '.join([bad] * n)}]" if n else bad
        with pytest.raises(ConfigError) as err:
            load_config(scenario, sets=[f"{path}={value}"])
        assert path in str(err.value) and "finite" in str(err.value), (bad, str(err.value))


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_non_finite_from_a_toml_file_and_overrides(tmp_path, bad):
    toml = tmp_path / "c.toml"
    toml.write_text(f"[barrier]\nepsilon = [{bad}, 1.0, 1.0, 1.0]\n")
    with pytest.raises(ConfigError, match=r"barrier\.epsilon\.0: Input should be a finite"):
        load_config("intersection", config_file=str(toml))
    with pytest.raises(ConfigError, match=r"noise\.rand_bound\.2"):
        load_config("highway", overrides={"noise": {"rand_bound": [1, 1, bad, 1]}})


def test_a_finite_value_still_passes():
    cfg = load_config("highway", sets=["robustness.epsilon=[1,2,3,4]", "env.gamma=0.9"])
    assert cfg.barrier.epsilon == (1, 2, 3, 4) and cfg.env.gamma == 0.9


def test_scenario_name_override_is_honoured_or_refused(tmp_path):
    assert load_config(sets=["scenario.name=highway"]).scenario.name == "highway"
    with pytest.raises(ConfigError, match="scenario.name: --set asks for 'highway'"):
        load_config("intersection", sets=["scenario.name=highway"])
    toml = tmp_path / "s.toml"
    toml.write_text('[scenario]\nname = "highway"\n')
    with pytest.raises(ConfigError, match="scenario.name: config file"):
        load_config("intersection", config_file=str(toml))
    assert load_config("highway", config_file=str(toml)).scenario.name == "highway"
