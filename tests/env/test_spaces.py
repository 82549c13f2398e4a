"""The environment's spaces and action names, for the paper's and the coordinated action sets."""

from __future__ import annotations

import numpy as np
import pytest

from safe_rmm.env import observation as obs_mod
from safe_rmm.env.spaces import env_spaces
from safe_rmm.env.view import STATE_PER_VEHICLE
from safe_rmm.settings import load_config


@pytest.mark.parametrize("action_set", ["paper", "coordinated"])
@pytest.mark.parametrize("scenario", ["intersection", "highway"])
def test_spaces_fit_the_config(scenario, action_set):
    cfg = load_config(scenario, sets=[f"planner.action_set={action_set}"])
    n_vehicles = cfg.scenario.n_cavs + cfg.scenario.n_hdvs
    sp = env_spaces(cfg, n_vehicles)
    n = cfg.planner.n_actions
    assert sp.action.n == n == len(sp.action_names) == len(set(sp.action_names))
    assert sp.observation["observation"].shape == (obs_mod.n_features(cfg.observation),)
    assert sp.observation["action_mask"].shape == (n,)
    assert sp.observation["action_mask"].dtype == np.int8
    assert sp.state.shape == (n_vehicles * STATE_PER_VEHICLE + 1,)
    assert sp.action_names[0].startswith("KEEP_LANE_MAX")
    coordinated = action_set == "coordinated"
    assert all(("/" in name) == coordinated for name in sp.action_names)
    if coordinated:  # the base actions repeated at every intent level
        assert n == cfg.planner.n_base * cfg.planner.intent_levels
