"""What the evaluate and falsify commands evaluate (:mod:`safe_rmm.cli_targets`)."""

from __future__ import annotations

import pytest

from safe_rmm.cli import build_parser
from safe_rmm.cli_args import ArgumentError
from safe_rmm.cli_targets import config_of, evaluation_target, same


def test_scenario_name_from_set_is_honoured_without_scenario_flag():
    args = build_parser().parse_args(["render", "--out", "x.gif", "--set", "scenario.name=highway"])
    assert config_of(args, args.scenario).scenario.name == "highway"
    args = build_parser().parse_args(["evaluate", "--out", "o"])
    assert config_of(args, args.scenario).scenario.name == "intersection"


def test_a_flag_that_contradicts_what_is_fixed_is_refused_naming_it():
    same("--controller", None, "robust_mpc", "method x's")  # not given: fine
    same("--controller", "robust_mpc", "robust_mpc", "method x's")  # the same: fine
    with pytest.raises(ArgumentError, match="--controller pid: contradicts method x's"):
        same("--controller", "pid", "robust_mpc", "method x's")


def test_a_method_fixes_the_controller_and_the_rule_policy():
    args = build_parser().parse_args(["evaluate", "--out", "o", "--method", "rule"])
    cfg, _policy, controller, labels = evaluation_target(args)
    assert (controller, labels) == ("robust_mpc", {"policy": "rule", "method": "rule"})
    bad = build_parser().parse_args(
        ["evaluate", "--out", "o", "--method", "rule", "--policy", "random"]
    )
    with pytest.raises(ArgumentError, match="--policy random"):
        evaluation_target(bad)
    scripted = build_parser().parse_args(["evaluate", "--out", "o"])
    assert evaluation_target(scripted)[2:] == ("simple", {"policy": "keep_lane_max"})
