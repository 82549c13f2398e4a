"""Perception (safe_rmm.env.perception): one percept per control tick, read by both the policy
and the controller; the metric channel is truth + the noise model's error, the lane reports are
made only when someone reads them."""

from __future__ import annotations

import numpy as np
import pytest

import safe_rmm
from safe_rmm.control.registry import make_controller
from safe_rmm.env.noise import NoiseConfig, make_noise
from safe_rmm.env.perception import Perception, lane_reports


@pytest.mark.parametrize("noise", ["none", "rand", "err_v"])
def test_a_percept_is_truth_plus_one_draw_of_the_noise(noise):
    env = safe_rmm.make_env("intersection", noise=noise, seed=2)
    env.reset()
    w = env.world
    twin = make_noise(noise, NoiseConfig())
    perception = Perception(twin, reports=False)
    perception.reset(np.random.default_rng(5), w)
    p = perception.perceive(w)
    ref = make_noise(noise, NoiseConfig())
    ref.reset(np.random.default_rng(5), w.cav_idx, w.n)
    assert np.array_equal(p.error, ref.error(w.time))
    assert np.array_equal(p.truth, w.truth())
    assert np.array_equal(p.perceived, w.truth()[None] + p.error)
    assert p.reports is None
    for k, i in enumerate(w.cav_idx):
        assert not p.error[k, i].any()  # the ego is exact


def test_the_environment_perceives_once_and_both_consumers_read_it():
    # the robust MPC reads the lane reports; the observation reads the same percept
    plain = safe_rmm.make_env("highway")
    env = safe_rmm.make_env(
        "highway", noise="rand", seed=3, controller=make_controller("robust_mpc", plain.cfg)
    )
    env.reset()
    assert env.perception.with_reports
    env.step({a: 0 for a in env.agents})
    w = env.world
    assert np.array_equal(env.percept.reports, lane_reports(w))
    assert np.array_equal(env.perceived, w.truth()[None] + env.error)
    scene = env._scene()
    assert scene.others is env.perceived and scene.lane_reports is env.percept.reports


def test_lane_reports_only_when_someone_reads_them():
    # lane keeping reads none; the observation's lane features do (on by default)
    env = safe_rmm.make_env("highway", seed=3, observation={"lane_features": False})
    env.reset()
    assert not env.perception.with_reports and env.percept.reports is None
    env = safe_rmm.make_env("highway", seed=3)
    env.reset()
    assert env.perception.with_reports
    assert np.array_equal(env.percept.reports, lane_reports(env.world))
