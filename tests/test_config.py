"""Configuration: defaults, TOML file, ``--set`` items and ``make_env(**overrides)`` all go through
one validation that rejects unknown keys and bad values with an error naming the field."""

from __future__ import annotations

import re

import pytest
from pydantic import Field, ValidationError

import safe_rmm
from safe_rmm.config import ConfigError, Frozen, deep_merge, parse_sets, parse_value
from safe_rmm.settings import Config, EnvConfig, flat_overrides, load_config

SCENARIOS = ("intersection", "highway")


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return repr(value)


def _write_toml(path, items: dict[str, object]) -> str:
    """Write ``{"section.field": value}`` as a TOML file."""
    sections: dict[str, list[str]] = {}
    for key, value in items.items():
        section, field = key.rsplit(".", 1)
        sections.setdefault(section, []).append(f"{field} = {_toml_value(value)}")
    text = "\n".join(f"[{s}]\n" + "\n".join(lines) + "\n" for s, lines in sections.items())
    path.write_text(text)
    return str(path)


def _nested(items: dict[str, object]) -> dict:
    out: dict = {}
    for key, value in items.items():
        *parents, field = key.split(".")
        node = out
        for p in parents:
            node = node.setdefault(p, {})
        node[field] = value
    return out


def _env_kwargs(items: dict[str, object]) -> dict:
    """``make_env`` keywords: a bare field name for the sections whose names ``make_env``'s own
    parameters shadow (``scenario``, ``noise``), a section dict for the others."""
    out: dict = {}
    for key, value in items.items():
        section, field = key.split(".", 1)
        if section in ("scenario", "noise"):
            out[field] = value
        else:
            out = deep_merge(out, _nested({key: value}))
    return out


def _sets(items: dict[str, object]) -> list[str]:
    return [f"{k}={_toml_value(v)}" for k, v in items.items()]


# ------------------------------------------------------------------------------------- defaults
@pytest.mark.parametrize("scenario", SCENARIOS)
def test_defaults_validate(scenario):
    cfg = load_config(scenario)
    assert isinstance(cfg, Config)
    assert cfg.scenario.name == scenario
    # a round trip through plain data validates to the same config
    assert Config.model_validate(cfg.model_dump()) == cfg
    # every section is its own class default
    for name, field in Config.model_fields.items():
        if name != "scenario":
            assert getattr(cfg, name) == field.annotation()
    assert cfg.env.ticks_per_decision * cfg.env.control_period == pytest.approx(
        cfg.env.decision_period
    )
    env = safe_rmm.make_env(scenario)
    assert env.cfg == cfg


def test_default_scenario_is_intersection():
    assert load_config().scenario.name == "intersection"


def test_defaults_themselves_are_validated():
    class Bad(Frozen):
        x: int = Field(-1, ge=0)

    with pytest.raises(ValidationError):
        Bad()


def test_config_is_frozen():
    cfg = load_config("highway")
    with pytest.raises(ValidationError):
        cfg.env.substep = 0.005


@pytest.mark.parametrize(("dp", "cp", "ticks"), [(0.2, 0.05, 4), (0.3, 0.1, 3), (0.1, 0.1, 1)])
def test_ticks_per_decision(dp, cp, ticks):
    assert EnvConfig(decision_period=dp, control_period=cp).ticks_per_decision == ticks


# ---------------------------------------------------------------------------------------- --set
def test_parse_sets_types():
    out = parse_sets(
        [
            "scenario.hdv_speed_range=[8,11]",
            " env.gamma = 0.9 ",
            "scenario.stop_go=false",
            "scenario.name=highway",
            "a.b.c=x=y",
        ]
    )
    assert out == {
        "scenario": {"hdv_speed_range": [8, 11], "stop_go": False, "name": "highway"},
        "env": {"gamma": 0.9},
        "a": {"b": {"c": "x=y"}},
    }
    assert parse_value("3") == 3 and isinstance(parse_value("3"), int)
    assert parse_value("word") == "word"


def test_parse_sets_errors():
    with pytest.raises(ConfigError, match="scenario.n_cavs"):
        parse_sets(["scenario.n_cavs"])
    with pytest.raises(ConfigError, match="scenario"):
        parse_sets(["scenario=1", "scenario.n_cavs=2"])


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_set_items_apply(scenario):
    sets = [
        "scenario.hdv_speed_range=[8,11]",
        "env.decision_period=0.1",
        "observation.n_neighbours=3",
    ]
    cfg = load_config(scenario, sets=sets)
    assert cfg.scenario.hdv_speed_range == (8.0, 11.0)
    assert cfg.env.decision_period == 0.1
    assert cfg.observation.n_neighbours == 3
    env = safe_rmm.make_env(scenario, sets=sets)
    assert env.cfg == cfg
    obs, _ = env.reset(seed=0)
    assert next(iter(obs.values()))["observation"].shape == (12 + 6 * 3 + 9,)  # + lane block


def test_toml_file(tmp_path):
    path = _write_toml(
        tmp_path / "run.toml",
        {
            "scenario.name": "highway",
            "scenario.n_lanes": 5,
            "scenario.hdv_speed_range": [8, 11],
            "env.decision_period": 0.1,
            "reward.own_weight": 0.5,
        },
    )
    cfg = load_config(config_file=path)
    assert cfg.scenario.name == "highway"
    assert cfg.scenario.n_lanes == 5
    assert cfg.scenario.hdv_speed_range == (8.0, 11.0)
    assert cfg.env.decision_period == 0.1
    assert cfg.reward.own_weight == 0.5
    env = safe_rmm.make_env("highway", config_file=path)
    assert env.cfg == cfg
    env.reset(seed=0)
    assert len(env.world.road.lanes) >= 4


def test_precedence_file_overrides_sets(tmp_path):
    """Defaults < TOML file < overrides < --set."""
    path = _write_toml(
        tmp_path / "p.toml", {"scenario.n_cavs": 2, "scenario.n_hdvs": 1, "env.gamma": 0.5}
    )
    cfg = load_config(
        "highway",
        path,
        sets=["scenario.n_cavs=4"],
        overrides={"scenario": {"n_cavs": 3, "n_hdvs": 2}},
    )
    assert cfg.scenario.n_cavs == 4  # --set wins
    assert cfg.scenario.n_hdvs == 2  # overrides beat the file
    assert cfg.env.gamma == 0.5  # the file beats the defaults
    env = safe_rmm.make_env("highway", config_file=path, sets=["scenario.n_cavs=4"], n_hdvs=2)
    assert env.cfg == cfg
    assert len(env.possible_agents) == 4


def test_make_env_bare_and_section_overrides():
    env = safe_rmm.make_env(
        "highway", n_lanes=5, decision_period=0.1, observation={"n_neighbours": 2}
    )
    assert env.cfg.scenario.n_lanes == 5
    assert env.cfg.env.decision_period == 0.1
    assert env.cfg.observation.n_neighbours == 2
    assert flat_overrides({"n_lanes": 4, "substep": 0.005}) == {
        "scenario": {"n_lanes": 4},
        "env": {"substep": 0.005},
    }


SECTION_CHANGES = {
    "scenario": {"n_cavs": 2},
    "env": {"gamma": 0.9},
    "noise": {"err_t_duration": 3.0},
    "vehicle": {"a_max": 3.0},
    "drivers": {"idm_b": 2.5},
    "planner": {"lc_timeout": 5.0},
    "observation": {"n_neighbours": 3},
    "reward": {"own_weight": 0.5},
    "train": {"lr_actor": 1e-4},
    "mpc": {"horizon": 5},
    "barrier": {"gamma": 0.3},
    "pid": {"kp": 1.2},
    "shield": {"tau": 0.5},
    "simple": {"speed_gain": 2.0},
    "rule": {"phi_s": 1.0},
    "robustness": {"epsilon": (3.0, 3.0, 3.0, 3.0)},
}


def test_section_changes_cover_every_section():
    assert set(SECTION_CHANGES) == set(Config.model_fields)


@pytest.mark.parametrize("section", sorted(SECTION_CHANGES))
def test_make_env_section_dict_override(section):
    """make_env's docstring: "**overrides: a section name with a dict
    (``scenario={"n_lanes": 4}``)" -- for every section of the config."""
    change = SECTION_CHANGES[section]
    env = safe_rmm.make_env("highway", **{section: change})
    for field, value in change.items():
        assert getattr(getattr(env.cfg, section), field) == value


def test_ambiguous_bare_override_is_rejected():
    # ``length`` is both a vehicle and a highway field
    with pytest.raises(ConfigError, match="length"):
        safe_rmm.make_env("highway", length=300.0)


def test_make_env_with_a_ready_config():
    cfg = load_config("highway", sets=["scenario.n_cavs=2"])
    env = safe_rmm.make_env("highway", config=cfg)
    assert env.cfg is cfg and len(env.possible_agents) == 2
    with pytest.raises(ValueError, match="highway"):
        safe_rmm.make_env("intersection", config=cfg)


def test_inputs_are_not_modified(tmp_path):
    overrides = {"scenario": {"n_cavs": 2}, "env": {"gamma": 0.9}}
    snapshot = {"scenario": {"n_cavs": 2}, "env": {"gamma": 0.9}}
    load_config("highway", overrides=overrides, sets=["env.gamma=0.8"])
    assert overrides == snapshot
    base, extra = {"a": {"b": 1}}, {"a": {"c": 2}}
    merged = deep_merge(base, extra)
    assert merged == {"a": {"b": 1, "c": 2}}
    merged["a"]["d"] = 3
    assert base == {"a": {"b": 1}} and extra == {"a": {"c": 2}}
    for left, right in (({"a": {"b": 1}}, {}), ({}, {"a": {"b": 1}})):  # one-sided sections
        merged = deep_merge(left, right)
        merged["a"]["b"] = 2
        assert (left or right) == {"a": {"b": 1}}


# ------------------------------------------------------------------------------ unknown keys
@pytest.mark.parametrize(
    ("scenario", "key", "value", "named"),
    [
        ("highway", "scenario.bogus_key", 1, "scenario.bogus_key"),
        ("intersection", "scenario.n_lanes", 4, "scenario.n_lanes"),  # a highway-only field
        ("highway", "env.bogus", 1.0, "env.bogus"),
        ("highway", "bogus_section.x", 1, "bogus_section"),
        ("highway", "highway.n_lanes", 4, "highway"),  # a scenario name is no section
    ],
)
def test_unknown_keys_rejected(tmp_path, scenario, key, value, named):
    item = {key: value}
    with pytest.raises(ConfigError, match=rf"(?m)^  {re.escape(named)}: Extra inputs"):
        load_config(scenario, sets=_sets(item))
    with pytest.raises(ConfigError, match=named):
        load_config(scenario, sets=_sets(item))
    with pytest.raises(ConfigError, match=named):
        load_config(scenario, config_file=_write_toml(tmp_path / "u.toml", item))
    with pytest.raises(ConfigError, match=named):
        load_config(scenario, overrides=_nested(item))
    if not key.startswith("scenario."):  # make_env(scenario={...}): see the test below
        with pytest.raises(ConfigError, match=named):
            safe_rmm.make_env(scenario, **_nested(item))


def test_unknown_bare_override_rejected():
    with pytest.raises(ConfigError, match="bogus_kw"):
        safe_rmm.make_env("highway", bogus_kw=1)


# -------------------------------------------------------------------------------- bad values
BAD = [
    ("highway", "scenario.lane_width", -3.75, "scenario.lane_width"),
    ("intersection", "scenario.lane_width", -3.5, "scenario.lane_width"),
    ("highway", "env.substep", 0.02, "env.substep"),
    ("intersection", "env.substep", 0.011, "env.substep"),
    ("highway", "env.substep", 0.0, "env.substep"),
    ("highway", "env.decision_period", 0.12, "env.decision_period"),
    ("intersection", "env.decision_period", 0.03, "env.decision_period"),  # < control_period
    ("highway", "env.control_period", 0.0, "env.control_period"),
    ("highway", "scenario.hdv_speed_range", [11, 8], "scenario.hdv_speed_range"),
    ("highway", "scenario.hdv_speed_range", [8], "scenario.hdv_speed_range"),
    ("intersection", "scenario.hdv_speed_range", "fast", "scenario.hdv_speed_range"),
    ("intersection", "scenario.n_cavs", 0, "scenario.n_cavs"),
    ("highway", "noise.rand_bound", [-1, 3, 3, 3], "noise.rand_bound"),
    ("highway", "noise.target_magnitude", [5, 4], "noise.target_magnitude"),
    ("highway", "observation.n_neighbours", 0, "observation.n_neighbours"),
    ("highway", "reward.own_weight", 1.5, "reward.own_weight"),
]


@pytest.mark.parametrize(("scenario", "key", "value", "named"), BAD)
def test_bad_values_rejected_identically_from_every_source(tmp_path, scenario, key, value, named):
    item = {key: value}
    messages = []
    with pytest.raises(ConfigError) as err:
        load_config(scenario, sets=_sets(item))
    messages.append(str(err.value))
    with pytest.raises(ConfigError) as err:
        load_config(scenario, config_file=_write_toml(tmp_path / "bad.toml", item))
    messages.append(str(err.value))
    with pytest.raises(ConfigError) as err:
        load_config(scenario, overrides=_nested(item))
    messages.append(str(err.value))
    with pytest.raises(ConfigError) as err:
        safe_rmm.make_env(scenario, **_env_kwargs(item))
    messages.append(str(err.value))
    # the line of the error starts with the field path (an element index may follow)
    assert re.search(rf"^  {re.escape(named)}(\.\d+)?: ", messages[0], re.M), messages[0]
    assert len(set(messages)) == 1, messages


def test_good_values_identical_from_every_source(tmp_path):
    item = {
        "scenario.hdv_speed_range": [8, 11],
        "env.decision_period": 0.1,
        "noise.rand_bound": [1, 2, 3, 4],
    }
    a = load_config("highway", sets=_sets(item))
    b = load_config("highway", config_file=_write_toml(tmp_path / "ok.toml", item))
    c = load_config("highway", overrides=_nested(item))
    d = safe_rmm.make_env("highway", **_env_kwargs(item)).cfg
    assert a == b == c == d
    assert a != load_config("highway")


@pytest.mark.parametrize("source", ["argument", "set", "file"])
def test_unknown_scenario(tmp_path, source):
    with pytest.raises(ConfigError, match="scenario.name") as err:
        if source == "argument":
            load_config("roundabout")
        elif source == "set":
            load_config(sets=["scenario.name=roundabout"])
        else:
            load_config(
                config_file=_write_toml(tmp_path / "s.toml", {"scenario.name": "roundabout"})
            )
    assert "roundabout" in str(err.value)
    with pytest.raises(ConfigError, match="scenario.name"):
        safe_rmm.make_env("roundabout")


def test_scenario_must_be_a_table():
    with pytest.raises(ConfigError, match="scenario"):
        load_config(sets=["scenario=3"])


def test_unknown_noise():
    with pytest.raises(ValueError, match="noise") as err:
        safe_rmm.make_env("highway", noise="gaussian")
    assert "gaussian" in str(err.value)


def test_config_file_errors(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        load_config("highway", config_file=str(tmp_path / "missing.toml"))
    bad = tmp_path / "broken.toml"
    bad.write_text("[scenario\nn_cavs = ")
    with pytest.raises(ConfigError, match="TOML"):
        load_config("highway", config_file=str(bad))


def test_config_error_is_a_value_error():
    assert issubclass(ConfigError, ValueError)


def test_rule_and_simple_sections_reach_their_components():
    """``--set rule.*`` / ``simple.*`` reach the rule policy and the lane-keeping controller
    (the env's default one and the registry's); the defaults are the components' own."""
    from safe_rmm.baselines.rule_config import RuleConfig
    from safe_rmm.control.registry import make_controller
    from safe_rmm.control.simple import SimpleConfig
    from safe_rmm.eval.policies import PolicySpec

    default = load_config("highway")
    assert default.rule == RuleConfig() and default.simple == SimpleConfig()
    cfg = load_config("highway", sets=["rule.phi_s=3.0", "simple.speed_gain=2.0"])
    env = safe_rmm.make_env("highway", config=cfg)
    assert env.controller.cfg.speed_gain == 2.0
    assert make_controller("simple", cfg).cfg.speed_gain == 2.0
    assert PolicySpec("rule", rule=cfg.rule)(env).cfg.phi_s == 3.0
