"""Scripted policies: ``free_lane``'s lane choice from the lane block."""

from __future__ import annotations

import numpy as np
import pytest

import safe_rmm
from safe_rmm.baselines.scripted import SCRIPTED, FreeLane
from safe_rmm.control.actions import CHANGE_LANE_LEFT, CHANGE_LANE_RIGHT, KEEP_LANE_MAX
from safe_rmm.control.registry import make_controller
from safe_rmm.env.observation import n_base


@pytest.fixture(scope="module")
def env():
    return safe_rmm.make_env("highway")


def _obs(env, own, left, right):
    """An observation whose lane block has predicted free distances own / left / right [m]
    (None: no such lane)."""
    cfg = env.cfg.observation
    x = np.zeros(n_base(cfg) + 9, dtype=np.float32)
    for k, free in enumerate((own, left, right)):
        if free is not None:
            x[n_base(cfg) + 3 * k : n_base(cfg) + 3 * k + 3] = (1.0, free / 50, free / 50)
    return x


def test_free_lane_takes_the_freer_offered_lane(env):
    pol, mask = FreeLane(env), np.ones(8, dtype=np.int8)
    assert pol.choose(_obs(env, 20, 60, 40), mask) == CHANGE_LANE_LEFT
    assert pol.choose(_obs(env, 20, 40, 60), mask) == CHANGE_LANE_RIGHT
    assert pol.choose(_obs(env, 20, 25, None), mask) == KEEP_LANE_MAX  # within the 10 m margin
    assert pol.choose(_obs(env, 100, 100, 100), mask) == KEEP_LANE_MAX
    mask[CHANGE_LANE_LEFT] = 0
    assert pol.choose(_obs(env, 20, 60, 40), mask) == CHANGE_LANE_RIGHT
    assert pol.choose(_obs(env, 20, 60, None), mask) == KEEP_LANE_MAX


def test_free_lane_changes_lanes_in_an_episode(env):
    env = safe_rmm.make_env("highway", controller=make_controller("robust_mpc", env.cfg))
    pol = SCRIPTED["free_lane"](env)
    obs, _ = env.reset(seed=0)
    actions = []
    while env.agents and env.world.time < 6.0:
        act = pol.act(obs)
        actions += list(act.values())
        obs, *_ = env.step(act)
    assert {CHANGE_LANE_LEFT, CHANGE_LANE_RIGHT} & set(actions)
    assert not env.world.collisions


def test_free_lane_needs_the_lane_block():
    env = safe_rmm.make_env("highway", observation={"lane_features": False})
    with pytest.raises(ValueError, match="lane_features"):
        FreeLane(env)
