"""The observations after a decision: the CAVs not done, the controller's mask restriction."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

import safe_rmm
from safe_rmm.env.observe import observe


def _env():
    env = safe_rmm.make_env("highway", noise="rand", seed=3)
    obs, _ = env.reset(seed=3)
    return env, obs


def test_observe_is_the_env_observation_and_leaves_the_done_out():
    env, obs = _env()
    n_cav = env.cfg.scenario.n_cavs
    done = np.zeros(n_cav, dtype=bool)
    done[1] = True
    out = observe(env._parts, env.percept, env._view, done)
    assert set(out.obs) == set(env.possible_agents) - {"cav_1"}
    for a, o in out.obs.items():  # the same instant gives the same features and masks
        assert np.array_equal(o["observation"], obs[a]["observation"])
        assert np.array_equal(o["action_mask"], obs[a]["action_mask"])
    assert np.array_equal(out.progress, env.progress)
    assert out.errors.shape == (n_cav, env.n_vehicles - 1, 4)


def test_the_controller_restricts_the_masks_of_the_cavs_not_done():
    env, obs = _env()
    seen = []

    def only_first(scene, k, mask):
        seen.append(k)
        out = np.zeros_like(mask)
        out[0] = 1
        return out

    controller = SimpleNamespace(action_mask=only_first, wants_lane_reports=False)
    parts = env._parts._replace(controller=controller)
    done = np.array([False, True, False])
    out = observe(parts, env.percept, env._view, done)
    assert seen == [0, 2]  # asked for the CAVs not done only
    for a, o in out.obs.items():
        assert o["action_mask"].tolist() == [1] + [0] * (env.n_actions - 1)
        assert obs[a]["action_mask"].sum() > 1  # the planner's own mask allows more
