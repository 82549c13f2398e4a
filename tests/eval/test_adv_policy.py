"""The policy adversary ``adv_policy`` through evaluation: ``evaluate --noise adv_policy`` for a
learned run and for the scripted policies that have action probabilities, refused for those
that have none, and ``reproduce --add-noise`` adding its column (learned methods only) while
the default columns stay the paper's four (tests/eval/test_reproduce_plan.py)."""

from __future__ import annotations

import json

import pytest

from safe_rmm.cli import main
from safe_rmm.config import ConfigError
from safe_rmm.eval.envspec import EnvSpec
from safe_rmm.eval.policies import PolicySpec
from safe_rmm.settings import load_config

SHORT = ["--set", "scenario.episode_time=2"]


def _evaluate(out, *args) -> int:
    return main(["evaluate", *args, "--out", str(out), "--no-progress", *SHORT])


def _cells(out) -> list[dict]:
    return json.loads((out / "results.json").read_text())["cells"]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A learned MP run of two training episodes on the highway."""
    folder = tmp_path_factory.mktemp("adv") / "run"
    args = ["train", "--method", "mp", "--scenario", "highway", "--episodes", "2"]
    args += ["--workers", "1", "--out", str(folder), "--no-progress", *SHORT]
    args += ["--set", "train.checkpoint_every=2", "--set", "train.epochs=1"]
    assert main(args) == 0
    return folder


def test_evaluate_a_learned_run_under_adv_policy(run, tmp_path):
    assert _evaluate(tmp_path, "--run", str(run), "--noise", "adv_policy", "--episodes", "1") == 0
    (cell,) = _cells(tmp_path)
    assert cell["noise"] == "adv_policy" and cell["method"] == "mp" and cell["episodes"] == 1


def test_a_learned_policy_evaluated_in_this_process_uses_one_torch_thread(run):
    """Its forward passes are tiny; a second thread made each about 40x dearer under load
    (the adversary calls the policy about 150 times per decision)."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        env = EnvSpec(load_config("highway"), "none", "simple")()
        PolicySpec("learned", run=str(run))(env)
        assert torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(before)


def test_keep_lane_max_is_not_attacked_and_plays_the_none_episodes(tmp_path):
    """Its probabilities ignore the observation: the adversary's error stays zero."""
    args = ["--scenario", "highway", "--policy", "keep_lane_max", "--episodes", "2"]
    for noise in ("none", "adv_policy"):
        assert _evaluate(tmp_path / noise, *args, "--noise", noise) == 0
    (none,), (adv,) = _cells(tmp_path / "none"), _cells(tmp_path / "adv_policy")
    assert adv["records"] == none["records"]


def test_a_policy_without_probabilities_is_refused(tmp_path, capsys):
    env = EnvSpec(load_config("highway"), "adv_policy", "simple")()
    with pytest.raises(ConfigError, match="random"):
        PolicySpec("scripted", "random")(env)
    args = ["--method", "rule", "--scenario", "highway", "--noise", "adv_policy"]
    assert _evaluate(tmp_path, *args) == 2
    err = capsys.readouterr().err
    assert "adv_policy" in err and "'rule' offers none" in err


def test_reproduce_adds_the_column_for_learned_methods_only(tmp_path):
    """... in a cell file of its own: the paper's cells of a finished reproduce are kept."""
    args = ["reproduce", "--quick", "--train-episodes", "2", "--episodes", "1", "--workers", "1"]
    args += ["--scenario", "highway", "--method", "mp", "--method", "rule", "--no-gifs"]
    args += ["--no-progress", "--set", "scenario.episode_time=1"]
    assert main([*args, "--out", str(tmp_path)]) == 0
    paper_cells = {p: p.stat().st_mtime_ns for p in tmp_path.glob("cells/*/*.json")}
    assert main([*args, "--add-noise", "adv_policy", "--out", str(tmp_path)]) == 0
    now = {p: p.stat().st_mtime_ns for p in tmp_path.glob("cells/*/*.json")}
    assert {p: now[p] for p in paper_cells} == paper_cells  # nothing evaluated again
    assert sorted(p.name for p in set(now) - set(paper_cells)) == ["mp_seed0__adv_policy.json"]
    got = {(c["method"], c["noise"]) for c in _cells(tmp_path)}
    paper = {"none", "rand", "err_v", "err_t"}
    assert got == {("mp", n) for n in paper | {"adv_policy"}} | {("rule", n) for n in paper}
    assert "adv_policy" in (tmp_path / "table.md").read_text()
    manifest = json.loads((tmp_path / "reproduce.json").read_text())
    assert manifest["noises"] == ["none", "rand", "err_v", "err_t", "adv_policy"]
