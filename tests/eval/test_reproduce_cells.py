"""``reproduce``'s cell keys without evaluating (pinned: the values since the last change of
the robust controller's defaults, ``barrier.commit_spare``; an added column's own key),
what changes them, and that a cell file is read back while its key holds and redone, and
rewritten, when it does not.

A config field added without joining its section's ``LATER_FIELDS`` changes every key, so
every saved cell is evaluated again (the pins fail first)."""

from __future__ import annotations

import json
from dataclasses import replace

import pytest

from safe_rmm.eval import reproduce_cells
from safe_rmm.eval.reproduce_cells import cell_key, evaluate_all, targets
from safe_rmm.eval.reproduce_plan import PAPER, QUICK, Plan, Timer
from safe_rmm.methods import get_method
from safe_rmm.settings import load_config

from .test_run_identity import SAVED

PAPER_NOISES = ("none", "rand", "err_v", "err_t")
RULE = {"policy": "rule", "method": "rule"}
# Since barrier.commit_spare (the robust controller changed, so cells saved before it
# are evaluated again; 049c2b2 to barrier.cross_chain_stop: c4a1e6ab10ea7d2f, bc1d67a02904d444,
# a136452c01096954, e465d41e1c9489b0, and 7c6290f6ca326830 for the adv_policy column; then to
# barrier.diverge_follow: cce2b3456fb45ac6, 7dad84fce9d43d99, cdd04ef98397667e, 490c52d001dc1741,
# ca3d699773ae30d5; then to barrier.box_corners: 04cb34aad3595cfb, 4dfcdb2cc764941d,
# cb42aa46749d6fef, 35e112d63f96e3dd, 91dbb6ce7abbd0e1; then to barrier.cross_chain_hurry:
# 07fe6e3c5e32b725, af14bb74f3664ba9, 43c27f3dba7fc198, 4754d0f2f7720444, 9f22a7522fb05941; then to
# mpc.solver = daqp by default: 3b994ab6b6cade6b, 288eef1002cc3cee, 73fac563733135be,
# 4e35c50804f5ca2b, 5ac2fc509d16b2bb; then to barrier.merge_commit: 8f96cf088bd44623,
# 858a4df85cf846b0, 361bd2b3b1f3de35, fc026548ef74315e, a832fe3737c480a2; then to
# barrier.clear_exit: 6635a9605193efcb, 5f87ed10255ac5ea, 411c7828e05cc359, d9743b8760bfea7d,
# b88aeb6943b043c4; then to barrier.clear_bits and train.imitate, new fields off by default (every
# key changes with the fields): cda6d7dc0ef4297b, a49d63ae3a7d35c1, deb39100a0cb4c9f,
# 4c4e895499a35dbe, 3adf54ab08ee91cb; then to barrier.clear_bits on by default: 91ea77658030ef04,
# 2d3b756035e06056, fbb2f00d98cccbcd, 0ac0c694aee36175, e4f2271e0ea52ecc; then to
# barrier.clear_follow: 97e471ef41f199f8, 38693395f45ed158, 5c83e885bf107ad6, 3efba4b16e805988,
# 4fb687729244ba86; then to barrier.commit_spare: 23664b3848db7be2, ab976c4aa744f9ad,
# 609d89a79dc85720, 6b054cb3e708f48b, 49cf07ae57e3c2d8)
RULE_KEY, LEARNED_KEY = "6b41e5763945710f", "f05c59a6740c99ae"
RULE_ADV_KEY = "e47a5030157551fa"  # the adv_policy column's own file
PAPER_RULE_KEYS = {"intersection": "9f6d0d1a1a7208d9", "highway": "d95598bb4c1af198"}


@pytest.fixture
def run(tmp_path, monkeypatch):
    """A run folder ``seed0`` (relative, so its label is the same in every test) with the
    config saved at 049c2b2, one checkpoint and a best one."""
    monkeypatch.chdir(tmp_path)
    ck = tmp_path / "seed0" / "checkpoints"
    ck.mkdir(parents=True)
    (tmp_path / "seed0" / "config.json").write_text(json.dumps(SAVED))
    (ck / "ckpt_000002.json").write_text("{}")
    (ck / "best.json").write_text(json.dumps({"sha256": "ab12"}))
    labels = {"policy": "learned", "method": "safe_rmm", "train_seed": 0, "run": "seed0"}
    return ck, {**labels, "checkpoint": "best@2"}


@pytest.fixture(scope="module")
def cfg():
    return load_config("highway", None, ())


def test_the_cell_keys_are_the_ones_the_saved_cells_carry(tmp_path, cfg, run):
    plan = Plan(out=tmp_path, budget=QUICK)
    assert cell_key(plan, cfg, RULE) == RULE_KEY
    assert cell_key(plan, cfg, RULE, PAPER_NOISES) == RULE_KEY  # the paper's columns: old keys
    assert cell_key(plan, cfg, RULE, ("adv_policy",)) == RULE_ADV_KEY
    assert cell_key(plan, cfg, run[1]) == LEARNED_KEY
    paper = Plan(out=tmp_path, budget=PAPER)
    for scenario, key in PAPER_RULE_KEYS.items():
        ((_, scenario_cfg, _, labels),) = targets(paper, scenario, "rule", {})
        assert cell_key(paper, scenario_cfg, labels) == key, scenario


def test_the_budget_the_seed_the_config_and_retraining_change_the_key(tmp_path, cfg, run):
    plan = Plan(out=tmp_path, budget=QUICK)
    assert cell_key(replace(plan, budget=replace(QUICK, eval_episodes=11)), cfg, RULE) != RULE_KEY
    assert cell_key(replace(plan, eval_seed=1), cfg, RULE) != RULE_KEY
    other = load_config("highway", None, ("scenario.n_cavs=2",))
    assert cell_key(plan, other, RULE) != RULE_KEY
    assert cell_key(replace(plan, workers=7, progress=False), cfg, RULE) == RULE_KEY
    ck, labels = run
    (ck / "ckpt_000004.json").write_text("{}")  # trained further: its cells are redone
    assert cell_key(plan, cfg, labels) != LEARNED_KEY


def test_the_rule_based_method_is_one_target_without_a_run(tmp_path):
    plan = Plan(out=tmp_path, budget=QUICK, scenarios=("highway",))
    (got,) = list(targets(plan, "highway", "rule", {}))
    name, cfg, policy, labels = got
    assert (name, policy.kind, labels) == ("rule", "rule", RULE)
    assert cfg.scenario.name == "highway"


def _rule_cells(plan, noise_tag: str) -> list[dict]:
    return [{"method": "rule", "noise": n, "tag": noise_tag} for n in plan.method_noises("rule")]


def test_a_cell_file_is_read_back_while_its_key_holds(tmp_path, monkeypatch, cfg):
    plan = Plan(out=tmp_path, budget=QUICK, scenarios=("highway",), methods=("rule",))
    calls = []

    def fake_run_jobs(jobs, *args, **kwargs):
        calls.append(jobs)
        return [_rule_cells(plan, "new") for _ in jobs]

    monkeypatch.setattr(reproduce_cells, "run_jobs", fake_run_jobs)
    path = tmp_path / "cells" / "highway" / "rule.json"
    path.parent.mkdir(parents=True)
    key = cell_key(plan, load_config("highway", None, ()), RULE)
    path.write_text(json.dumps({"key": key, "cells": _rule_cells(plan, "saved")}))
    timer = Timer(tmp_path / "timing.json")
    assert evaluate_all(plan, {}, timer) == _rule_cells(plan, "saved")
    assert calls == [] and timer.parts == {}

    path.write_text(json.dumps({"key": "stale", "cells": _rule_cells(plan, "saved")}))
    assert evaluate_all(plan, {}, timer) == _rule_cells(plan, "new")
    ((job,),) = calls
    assert (job.noises, job.controller, job.episodes, job.labels) == (
        PAPER_NOISES,
        get_method("rule").controller,
        QUICK.eval_episodes,
        RULE,
    )
    assert json.loads(path.read_text()) == {"key": key, "cells": _rule_cells(plan, "new")}
    assert list(timer.parts) == ["evaluate/highway"]
