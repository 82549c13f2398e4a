"""The perception bound eps is one section of the run config (``robustness``,
:mod:`safe_rmm.robustness`): every consumer takes its bound from it, one ``--set`` reaches them
all, a contradicting consumer field is refused naming both, and every noise model's error lies
within it (with negative controls that the check detects a noise beyond it)."""

from __future__ import annotations

import pytest

import safe_rmm
from safe_rmm.baselines.rule_config import RuleConfig
from safe_rmm.config import ConfigError, validate
from safe_rmm.control.barrier_config import BarrierConfig
from safe_rmm.control.shield_config import ShieldConfig
from safe_rmm.env.noise import NOISES, NoiseConfig
from safe_rmm.eval.policies import PolicySpec
from safe_rmm.eval.run_folder import check_resume, upgraded
from safe_rmm.eval.training import fingerprint, method_config, run_key
from safe_rmm.marl.config import TrainConfig
from safe_rmm.robustness import PERCEPTION_BOUND, RobustnessConfig
from safe_rmm.settings import BOUND_FIELDS, Config, load_config


def test_every_noise_model_lies_within_the_section():
    cfg, eps = NoiseConfig(), RobustnessConfig().epsilon
    bounds = {name: cfg.bounds(name) for name in NOISES}
    assert all(b <= e for bs in bounds.values() for b, e in zip(bs, eps, strict=True)), bounds
    assert max(cfg.bound(name) for name in NOISES) == max(
        eps
    )  # tight: err_t / err_v, the adversaries
    assert load_config("intersection").noise_beyond_bound() == []


@pytest.mark.parametrize(
    ("sets", "beyond"),
    [
        (["noise.rand_bound=[3,3,3,6]"], ["rand"]),
        (["noise.adv_bound=5.6"], ["adv_ctrl"]),
        (["noise.adv_policy_bound=5.6"], ["adv_policy"]),
        (["noise.target_jitter=0.6"], ["err_t", "err_v"]),
        (
            ["robustness.epsilon=[5.5,5.5,5.5,2.9]"],
            ["rand", "err_t", "err_v", "adv_ctrl", "adv_policy"],
        ),
        (["robustness.epsilon=5"], ["err_t", "err_v", "adv_ctrl", "adv_policy"]),
    ],
)
def test_a_noise_beyond_the_section_is_detected(sets, beyond):
    """Negative controls: a noise bound above the section (or a section below the noise)."""
    assert load_config("highway", sets=sets).noise_beyond_bound() == beyond


def test_every_consumer_defaults_to_the_bound():
    assert BarrierConfig().epsilon == (PERCEPTION_BOUND,) * 4 == RobustnessConfig().epsilon
    assert ShieldConfig(robust=True).eps == PERCEPTION_BOUND and ShieldConfig().eps == 0.0
    rule = RuleConfig()
    assert rule.epsilon == rule.epsilon_speed == PERCEPTION_BOUND
    assert TrainConfig().eps_max == PERCEPTION_BOUND
    assert NoiseConfig().adv_bound == PERCEPTION_BOUND


def _bounds(cfg: Config) -> dict[str, object]:
    return {
        "barrier": cfg.barrier.epsilon,
        "shield": ShieldConfig.model_validate({**cfg.shield.model_dump(), "robust": True}).eps,
        "rule": (cfg.rule.epsilon, cfg.rule.epsilon_speed),
        "train": cfg.train.eps_max,
    }


def test_one_set_reaches_barrier_shield_rule_and_learner():
    """``--set robustness.epsilon`` reaches the components themselves: the robust MPC's barrier,
    the robust shield, the rule policy and the robust learner's config."""
    cfg = method_config("safe_rmm", "intersection", sets=["robustness.epsilon=3"])
    assert _bounds(cfg) == {"barrier": (3.0,) * 4, "shield": 3.0, "rule": (3.0, 3.0), "train": 3.0}
    env = safe_rmm.make_env("intersection", config=cfg, controller="robust_mpc")
    assert env.controller.barrier.epsilon == (3.0,) * 4
    robust_shield = load_config("intersection", sets=["robustness.epsilon=3", "shield.robust=true"])
    shield_env = safe_rmm.make_env("intersection", config=robust_shield, controller="pid_shield")
    assert shield_env.controller.shield.cfg.eps == 3.0
    assert PolicySpec("rule", rule=cfg.rule)(env).cfg.epsilon == 3.0
    # per component: positions and speeds apart, the one-bound consumers take the largest
    aniso = load_config("highway", sets=["robustness.epsilon=[1,2,3,4]"])
    assert _bounds(aniso) == {
        "barrier": (1.0, 2.0, 3.0, 4.0),
        "shield": 4.0,
        "rule": (2.0, 4.0),
        "train": 4.0,
    }


def test_the_defaults_are_unchanged():
    """At the defaults every consumer field dumps as before the section (the shield's None)."""
    b = PERCEPTION_BOUND
    want = {"barrier": (b,) * 4, "shield": b, "rule": (b, b), "train": b}
    assert _bounds(load_config("highway")) == want
    dump = load_config("highway").model_dump(mode="json")
    assert dump["shield"]["error_bound"] is None and dump["barrier"]["epsilon"] == [5.5] * 4


@pytest.mark.parametrize(("name", "field"), list(BOUND_FIELDS))
def test_a_contradicting_consumer_field_is_refused_naming_both(name, field):
    value = "[1,1,1,1]" if field == "epsilon" and name == "barrier" else "1.0"
    with pytest.raises(ConfigError) as err:
        load_config("highway", sets=[f"{name}.{field}={value}"])
    assert f"{name}.{field}" in str(err.value) and "robustness.epsilon" in str(err.value)
    # the same value as the section's is accepted (a saved run's config holds them all)
    same = "[1,1,1,1]" if name == "barrier" else "1.0"
    cfg = load_config("highway", sets=["robustness.epsilon=1", f"{name}.{field}={same}"])
    assert cfg.barrier.epsilon == (1.0,) * 4


@pytest.mark.parametrize("bad", ["-1", "[1,1,-0.5,1]", "nan", "inf", "[1,1,1,-inf]", "true"])
def test_a_bad_section_is_refused_naming_it(bad):
    with pytest.raises(ConfigError, match=r"robustness\.epsilon"):
        load_config("highway", sets=[f"robustness.epsilon={bad}"])


def test_a_saved_run_from_before_the_section_keeps_its_identity_and_resumes():
    """A run saved before the section (no ``robustness`` in its config) validates, has the
    same fingerprint and run key, and resumes with the config it gives today."""
    cfg = method_config("safe_rmm", "highway")
    old = cfg.model_dump(mode="json")
    del old["robustness"]
    loaded = validate(Config, upgraded(old))
    assert loaded == cfg
    assert fingerprint("safe_rmm", 0, loaded) == fingerprint("safe_rmm", 0, cfg)
    assert run_key("safe_rmm", 0, loaded) == run_key("safe_rmm", 0, cfg)
    check_resume({"method": "safe_rmm", "seed": 0, "config": old}, "safe_rmm", 0, cfg)
    # a saved non-default bound becomes the section; a resume that changes it is refused
    old3 = method_config("safe_rmm", "highway", sets=["robustness.epsilon=3"]).model_dump()
    del old3["robustness"]
    assert validate(Config, upgraded(old3)).robustness.epsilon == (3.0,) * 4
    with pytest.raises(ConfigError, match="barrier.epsilon"):
        check_resume({"method": "safe_rmm", "seed": 0, "config": old3}, "safe_rmm", 0, cfg)


def test_a_saved_config_as_base_follows_a_set_of_the_section():
    """Evaluating a saved run's config with ``--set robustness.epsilon`` (the CLI and reproduce
    load it as the base) reaches every consumer; a consumer field set on top is refused."""
    base = load_config("highway").model_dump(mode="json")
    cfg = load_config("highway", sets=["robustness.epsilon=2"], base=base)
    assert _bounds(cfg) == {"barrier": (2.0,) * 4, "shield": 2.0, "rule": (2.0, 2.0), "train": 2.0}
    with pytest.raises(ConfigError, match=r"rule\.epsilon_speed .*robustness\.epsilon"):
        load_config("highway", sets=["rule.epsilon_speed=2"], base=base)
