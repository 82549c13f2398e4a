"""The control ticks of one decision period: the loop's summary, its last percept and results,
the scene the controller is handed, and the refused intents."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

import safe_rmm
from safe_rmm.control.base import ControlResult
from safe_rmm.env.ticks import note_refusals, run_ticks, scene_now


@pytest.mark.parametrize("scenario", ["highway", "intersection"])
def test_run_ticks_ends_one_decision_period_later_with_its_percept(scenario):
    env = safe_rmm.make_env(scenario, seed=2)
    env.reset(seed=2)
    world, cfg = env.world, env.cfg
    t0, n_cav = world.time, cfg.scenario.n_cavs
    run = run_ticks(env._parts, env.percept)
    assert world.time == pytest.approx(t0 + cfg.env.decision_period)
    truth = np.c_[
        world.state[:, :2],
        world.state[:, 3] * np.cos(world.state[:, 2]),
        world.state[:, 3] * np.sin(world.state[:, 2]),
    ]
    np.testing.assert_allclose(run.percept.truth, truth, atol=1e-9)  # the world after the ticks
    assert run.results is not None and len(run.results) == n_cav
    assert run.stats.fallback.shape == run.stats.speed_sum.shape == run.stats.hits.shape == (n_cav,)
    assert ((run.stats.fallback >= 0) & (run.stats.fallback <= 1)).all()
    assert (run.stats.hits == 0).all()  # no contact in the first 0.2 s
    # the speed sum is over the ticks: about ticks x the speeds now (0.2 s of driving)
    v_now = world.state[world.cav_idx, 3]
    assert (run.stats.speed_sum > 0).all()
    assert run.stats.speed_sum == pytest.approx(cfg.env.ticks_per_decision * v_now, rel=0.2)


def test_scene_now_hands_the_percept_and_the_references():
    env = safe_rmm.make_env("highway", noise="rand", seed=4)
    env.reset(seed=4)
    scene = scene_now(env._parts, env.percept)
    assert np.array_equal(scene.others, env.percept.perceived)  # the perceived, not the truth
    assert not np.array_equal(scene.others, np.broadcast_to(env.truth, scene.others.shape))
    assert len(scene.refs) == env.cfg.scenario.n_cavs
    assert scene.lane_reports is None  # lane keeping reads no lane reports
    assert scene.intent is None  # the paper's action set has no intents


def test_note_refusals_refuses_only_the_refused_intents():
    refused: list[int] = []
    planner = SimpleNamespace(refuse=refused.append)
    results = [
        ControlResult(np.zeros(2), info={"intent": "go"}),
        ControlResult(np.zeros(2), info={"intent": "refused"}),
        ControlResult(np.zeros(2)),
        ControlResult(np.zeros(2), info={"intent": "refused"}),
    ]
    note_refusals(planner, results)
    assert refused == [1, 3]
