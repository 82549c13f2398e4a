"""Falsification: the search finds the collisions of a controller that ignores everyone, its
cases replay exactly, and a small budget finds no avoidable one for RULE."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest

from safe_rmm.cli import main
from safe_rmm.eval.falsify import INVALID, Target, _poly_gap, _spawn_rng, body_gap, falsify
from safe_rmm.eval.falsify_space import decode, describe, dimension
from safe_rmm.eval.falsify_state import Search
from safe_rmm.eval.policies import PolicySpec
from safe_rmm.scenarios import SCENARIOS
from safe_rmm.settings import load_config

KLM = PolicySpec("scripted", "keep_lane_max")


def test_body_gap_is_the_distance_between_rectangles():
    box = np.array([[1.0, 0.5], [1.0, -0.5], [-1.0, -0.5], [-1.0, 0.5]])
    assert _poly_gap(box, box + [3.0, 0.0]) == pytest.approx(1.0)
    assert _poly_gap(box, box + [3.0, 4.0]) == pytest.approx(np.hypot(1.0, 3.0))
    world = SimpleNamespace(
        state=np.array([[0.0, 0, 0, 0], [7.5, 0, 0, 0], [0, 10, 0, 0]]),
        n=3,
        length=np.full(3, 4.5),
        width=np.full(3, 1.8),
        cav_idx=np.array([0]),
    )
    assert body_gap(SimpleNamespace(world=world)) == pytest.approx(3.0)


@pytest.mark.parametrize("name", ["intersection", "highway"])
def test_decode_maps_the_cube_onto_the_documented_ranges(name):
    cfg = load_config(name)
    scen = SCENARIOS[name]
    layout = scen.layout(cfg.scenario)
    base = scen.spawn(cfg.scenario, layout, np.random.default_rng(1), cfg.vehicle)
    rng, n_ok = np.random.default_rng(0), 0
    for _ in range(30):
        sp = decode(
            cfg.scenario, layout, base, rng.uniform(size=dimension(cfg.scenario)), cfg.vehicle
        )
        if sp is None:
            continue
        n_ok += 1
        v_cav = sp.state[: cfg.scenario.n_cavs, 3]
        lo, hi = cfg.scenario.cav_speed_range
        assert ((lo <= v_cav) & (v_cav <= hi)).all()
        assert list(sp.lane) == list(base.lane)
    assert n_ok >= 5


def test_falsify_finds_and_replays_the_collisions_of_a_blind_controller(tmp_path, capsys):
    cfg = load_config("intersection", sets=["scenario.episode_time=6.0"])
    s = falsify(
        Target(cfg, KLM, "simple", "none", "klm"), Search(8, restart_every=8), tmp_path, False
    )
    assert s["evaluations"] == 8 and s["collisions"] >= 1
    assert s["avoidable"] + s["unavoidable_at_spawn"] == s["collisions"]
    assert s["best_objective"] < 0 < INVALID
    case = json.loads(open(s["cases"][0]).read())
    assert case["class"] in ("avoidable", "unavoidable_at_spawn") and case["collisions"]
    # the case file describes the spawn the episode started from (what --replay plays)
    layout = SCENARIOS[cfg.scenario.name].layout(cfg.scenario)
    base = SCENARIOS[cfg.scenario.name].spawn(
        cfg.scenario, layout, _spawn_rng(case["episode_seed"]), cfg.vehicle
    )
    start = decode(cfg.scenario, layout, base, np.asarray(case["u"]), cfg.vehicle)
    assert case["spawn"] == json.loads(json.dumps(describe(cfg.scenario, start)))
    assert main(["falsify", "--replay", s["cases"][0], "--out", str(tmp_path / "r")]) == 0
    assert "as recorded" in capsys.readouterr().out
    assert (tmp_path / "r" / "case_0000.gif").stat().st_size > 0


def test_small_budget_finds_no_avoidable_collision_for_rule(tmp_path):
    """The suite's small budget (the documented long run is in the README)."""
    assert (
        main(
            [
                "falsify",
                "--method",
                "rule",
                "--scenario",
                "highway",
                "--budget",
                "3",
                "--out",
                str(tmp_path),
                "--no-progress",
                "--set",
                "scenario.episode_time=4.0",
            ]
        )
        == 0
    )
    s = json.loads((tmp_path / "falsify.json").read_text())
    assert s["evaluations"] == 3 and s["avoidable"] == 0
    assert s["best_objective"] > 0  # the bodies never touched
