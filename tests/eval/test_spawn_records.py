"""Evaluation records: spawns outside the safe set marked, HDV-HDV collisions visible, and a
seed that cannot spawn skipped without aborting its cell."""

from __future__ import annotations

import numpy as np

from safe_rmm.eval.envspec import EnvSpec
from safe_rmm.eval.episode import run_episode
from safe_rmm.eval.evaluate import format_table, summarise
from safe_rmm.eval.policies import PolicySpec
from safe_rmm.eval.runner import evaluate
from safe_rmm.scenarios import SCENARIOS
from safe_rmm.scenarios.base import SpawnError
from safe_rmm.settings import load_config

KLM = PolicySpec("scripted", "keep_lane_max")
TIGHT = ["scenario.spawn_margin=0", "scenario.spawn_headway=0", "scenario.n_cavs=6"]


def test_spawns_outside_the_safe_set_are_marked_and_kept_out_of_the_safety_count():
    cfg = load_config("intersection", sets=[*TIGHT, "scenario.episode_time=1.0"])
    cell = evaluate(cfg, ["none"], KLM, "simple", 3, 0, {"policy": "klm"}, progress=False)[0]
    barriers = [r["spawn_barrier"] for r in cell["records"]]
    assert all(b < 0 for b in barriers), barriers  # bodies 0-1 m apart, follower faster
    assert cell["unsafe_spawn_episodes"] == 3
    assert cell["collision_episodes_safe_spawn"] == 0
    # negative control: the paper's setting spawns inside it on these seeds
    cfg = load_config("intersection", sets=["scenario.episode_time=1.0"])
    cell = evaluate(cfg, ["none"], KLM, "simple", 3, 0, {"policy": "klm"}, progress=False)[0]
    assert all(r["spawn_barrier"] >= 0 for r in cell["records"])
    assert cell["unsafe_spawn_episodes"] == 0
    assert cell["collision_episodes_safe_spawn"] == cell["collision_episodes"]


def test_hdv_hdv_collisions_are_counted_apart_from_the_cav_ones():
    """Two red-light runners on opposite arms hit each other in this episode (seed found by
    search); the CAV count keeps its definition (onsets with a CAV)."""
    cfg = load_config("intersection", sets=["scenario.n_hdvs=4"])
    env = EnvSpec(cfg, "none", "simple")()
    rec = run_episode(env, KLM(env), 2597619198)
    kind = env.world.kind
    assert rec.hdv_collision_events == len(rec.hdv_collisions) >= 1
    assert all(kind[i] == 1 and kind[j] == 1 for i, j, *_ in rec.hdv_collisions)
    assert all(kind[i] == 0 or kind[j] == 0 for i, j, *_ in rec.collisions)
    assert rec.collision_events + rec.hdv_collision_events == len(env.world.collisions)
    cell = summarise(
        [rec], scenario="intersection", noise="none", controller="simple", policy="klm"
    )
    assert cell["hdv_collision_episodes"] == 1 and cell["hdv_collision_events"] >= 1
    assert "hdv-hdv" in format_table([cell])


def test_a_seed_that_cannot_spawn_does_not_abort_the_cell(monkeypatch):
    scen = SCENARIOS["highway"]
    real = type(scen).spawn
    bad = []

    def flaky(self, cfg, layout, rng, vehicle):
        if not bad:
            bad.append(1)
            raise SpawnError("scenario.n_cavs: cannot spawn (test)")
        return real(self, cfg, layout, rng, vehicle)

    monkeypatch.setattr(type(scen), "spawn", flaky)
    cfg = load_config("highway", sets=["scenario.episode_time=1.0"])
    cell = evaluate(cfg, ["none"], KLM, "simple", 3, 0, {"policy": "klm"}, progress=False)[0]
    assert cell["episodes"] == 2 and len(cell["records"]) == 2
    assert [f["error"] for f in cell["spawn_failures"]] == ["scenario.n_cavs: cannot spawn (test)"]
    assert np.isfinite(cell["efficiency_return_mean"])
