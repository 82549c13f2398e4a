"""A falsification search loses nothing (eval/falsify_state.py): its state is saved after every
restart and when it stops, a resumed or extended search equals an uninterrupted one, an earlier
search is never overwritten without --force, and a resume that contradicts the saved search is
refused naming the flag."""

from __future__ import annotations

import json
import os
import signal

import pytest

import safe_rmm.eval.falsify as falsify_module
from safe_rmm.cli import main
from safe_rmm.config import ConfigError
from safe_rmm.errors import Interrupted
from safe_rmm.eval.falsify import Target, falsify, saved_target
from safe_rmm.eval.falsify_state import STATE_FILE, Search, load, resumed_search
from safe_rmm.eval.policies import PolicySpec
from safe_rmm.settings import load_config

# a blind controller collides often and fast; restarts of one CMA-ES generation (10 points)
TARGET = Target(
    load_config("intersection", sets=["scenario.episode_time=6.0"]),
    PolicySpec("scripted", "keep_lane_max"),
    "simple",
    "none",
    "klm",
    ["scenario.episode_time=6.0"],
)
FULL = Search(23, seed=0, restart_every=3)  # restarts 0 and 1 whole, restart 2 cut at 3


def _found(out) -> dict:
    """What a search found, without where it was written."""
    state = json.loads((out / STATE_FILE).read_text())
    cases = [json.loads((out / "cases" / os.path.basename(p)).read_text()) for p in state["cases"]]
    return {
        "history": state["history"],
        "best": (state["best_objective"], state["best"]),
        "cases": [(c["episode_seed"], c["u"], c["collisions"], c["class"]) for c in cases],
        "files": sorted(p.name for p in (out / "cases").iterdir()),
    }


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    out = tmp_path_factory.mktemp("full")
    s = falsify(TARGET, FULL, out, progress=False)
    assert s["evaluations"] == 23 and s["collisions"] > 0  # cases to compare
    return _found(out)


def test_an_extended_search_equals_one_search_of_the_larger_budget(tmp_path, uninterrupted):
    falsify(TARGET, Search(13, 0, 3), tmp_path, progress=False)  # cuts restart 1 short
    state = load(tmp_path)
    assert state["complete"] and state["restarts_done"] == 1 and len(state["history"]) == 13
    longer = resumed_search(state, tmp_path, 23, None, None)
    falsify(saved_target(state["target"]), longer, tmp_path, progress=False, resume=True)
    assert _found(tmp_path) == uninterrupted


def test_a_signal_stops_the_search_saved_and_a_resume_finishes_it(
    tmp_path, monkeypatch, uninterrupted
):
    inner, calls = falsify_module.evaluate_point, []

    def evaluate_point(*args):
        calls.append(1)
        if len(calls) == 15:  # inside restart 1
            os.kill(os.getpid(), signal.SIGINT)
        return inner(*args)

    monkeypatch.setattr(falsify_module, "evaluate_point", evaluate_point)
    with pytest.raises(Interrupted, match="--resume") as stopped:
        falsify(TARGET, FULL, tmp_path, progress=False)
    assert stopped.value.signum == signal.SIGINT
    state = load(tmp_path)
    assert not state["complete"] and state["restarts_done"] == 1
    assert len(state["history"]) == 15  # everything found is in the file
    monkeypatch.setattr(falsify_module, "evaluate_point", inner)
    assert main(["falsify", "--out", str(tmp_path), "--resume", "--no-progress"]) == 0
    assert _found(tmp_path) == uninterrupted
    state = load(tmp_path)
    assert state["complete"]
    assert [x["from_evaluation"] for x in state["sessions"]] == [0, 10]  # restart 1 again
    assert all(x["versions"]["git_commit"] for x in state["sessions"])


def test_restarts_that_converge_early_still_spend_the_whole_budget(tmp_path, monkeypatch):
    # a flat objective makes every CMA-ES run stop by itself after a few generations, long
    # before restart_every: the search must go on with new restarts until the budget is spent
    monkeypatch.setattr(falsify_module, "evaluate_point", lambda *args: (1.0, None, None))
    s = falsify(TARGET, Search(400, 0, 1000), tmp_path, progress=False)
    state = load(tmp_path)
    assert s["evaluations"] == 400 and state["complete"]
    assert state["restarts_done"] >= 2  # converged restarts, none cut by restart_every
    per = [sum(h["restart"] == r for h in state["history"]) for r in range(state["restarts_done"])]
    assert max(per) < 1000


def test_resuming_a_finished_search_says_so_and_touches_nothing(tmp_path, monkeypatch, capsys):
    falsify(TARGET, Search(4, 0, 4), tmp_path, progress=False)
    before = (tmp_path / STATE_FILE).read_bytes()

    def evaluate_point(*args):
        raise AssertionError("a finished search was evaluated again")

    monkeypatch.setattr(falsify_module, "evaluate_point", evaluate_point)
    assert main(["falsify", "--out", str(tmp_path), "--resume", "--no-progress"]) == 0
    assert "already complete (4 of 4 evaluations); nothing to do" in capsys.readouterr().out
    assert (tmp_path / STATE_FILE).read_bytes() == before


def test_an_earlier_search_is_kept_unless_forced(tmp_path):
    falsify(TARGET, Search(4, 0, 4), tmp_path, progress=False)
    before = (tmp_path / STATE_FILE).read_bytes()
    with pytest.raises(ConfigError, match="--resume continues it, --force starts anew"):
        falsify(TARGET, Search(4, 1, 4), tmp_path, progress=False)
    assert (tmp_path / STATE_FILE).read_bytes() == before
    (tmp_path / "notes.txt").write_text("mine")
    s = falsify(TARGET, Search(4, 1, 4), tmp_path, progress=False, force=True)
    assert load(tmp_path)["search"]["seed"] == 1 and s["evaluations"] == 4
    assert (tmp_path / "notes.txt").read_text() == "mine"  # only the search's files go
    names = {os.path.basename(p) for p in s["cases"]}
    assert {p.name for p in (tmp_path / "cases").iterdir()} == names


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--method", "rule"], "--method: --resume continues the search saved in"),
        (["--seed", "5"], "has 0, this command gives 5; drop --seed"),
        (["--restart-every", "7"], "has 4, this command gives 7; drop --restart-every"),
        (["--budget", "2"], "--budget 2: the search being resumed has spent 4"),
        (["--force"], "--force: --resume continues"),
    ],
)
def test_a_resume_that_contradicts_the_saved_search_is_refused(tmp_path, capsys, flags, message):
    falsify(TARGET, Search(4, 0, 4), tmp_path, progress=False)
    before = (tmp_path / STATE_FILE).read_bytes()
    assert main(["falsify", "--out", str(tmp_path), "--resume", *flags]) == 2
    assert message in capsys.readouterr().err
    assert (tmp_path / STATE_FILE).read_bytes() == before


def test_a_resume_needs_a_saved_search(tmp_path, capsys):
    assert main(["falsify", "--out", str(tmp_path), "--resume"]) == 2
    assert "holds no falsification" in capsys.readouterr().err
    (tmp_path / STATE_FILE).write_text("{}")
    assert main(["falsify", "--out", str(tmp_path), "--resume"]) == 2
    assert "not a resumable falsification" in capsys.readouterr().err


def test_the_saved_target_is_the_target(tmp_path):
    """What a state or case file records plays the same target again (a RULE policy takes its
    section from the recorded config)."""
    from safe_rmm.eval.falsify import target_record

    cfg = load_config("highway", sets=["rule.phi_s=1.5"])
    rule = Target(cfg, PolicySpec("rule", rule=cfg.rule), "pid", "rand", "rule", ["x=1"])
    for target in (TARGET, rule):
        back = saved_target(json.loads(json.dumps(target_record(target))))
        assert back.cfg == target.cfg and back.policy == target.policy
        assert (back.controller, back.noise, back.label, back.sets) == (
            target.controller, target.noise, target.label, target.sets,
        )  # fmt: skip
