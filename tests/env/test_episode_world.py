"""The episode's world is its spawn: states, kinds, lanes and the HDVs' drivers."""

from __future__ import annotations

import numpy as np
import pytest

from safe_rmm.env.episode_world import build_world
from safe_rmm.scenarios import SCENARIOS
from safe_rmm.settings import load_config
from safe_rmm.sim.world import HDV


@pytest.mark.parametrize("scenario", ["intersection", "highway"])
def test_world_starts_at_the_spawn(scenario):
    cfg = load_config(scenario)
    sc = SCENARIOS[scenario]
    layout = sc.layout(cfg.scenario)
    spawn_ss, drivers_ss = np.random.SeedSequence(7).spawn(2)
    sp = sc.spawn(cfg.scenario, layout, np.random.default_rng(spawn_ss), cfg.vehicle)
    start = sp.state.copy()
    world = build_world(cfg, layout, sp, drivers_ss)
    assert np.array_equal(world.state, start)
    assert np.array_equal(world.kind, sp.kind) and np.array_equal(world.lane, sp.lane)
    assert world.time == 0.0 and world.road is layout.road
    assert world.lane_width == layout.road.lanes[0].width
    hdv = np.flatnonzero(sp.kind == HDV)
    assert len(world.cav_idx) == cfg.scenario.n_cavs and len(hdv) == cfg.scenario.n_hdvs
    # the HDVs are driven: a few substeps later they moved, as their drivers say
    world.step(np.zeros((len(world.cav_idx), 2)), 0.5)
    assert not np.array_equal(world.state[hdv, :2], start[hdv, :2])
