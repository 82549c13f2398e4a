"""The stopping-distance barrier: its gradient, its wall, and invariance under braking."""

from __future__ import annotations

import numpy as np
import pytest

from safe_rmm.control.barrier import stop_barrier
from safe_rmm.control.barrier_config import PRECEDING, STOP, BarrierConfig
from safe_rmm.control.base import Reference
from safe_rmm.control.mpc_bicycle import rollout
from safe_rmm.control.mpc_model import MpcConfig, prepare
from safe_rmm.control.mpc_slots import slot_count, stop_wall
from safe_rmm.control.neighbours import Neighbour, Selection
from safe_rmm.sim.dynamics import VehicleConfig
from tests.control.conftest import highway_road

VC = VehicleConfig()
B = -VC.a_min


@pytest.mark.parametrize("v", [0.3, 5.0, 19.0])
def test_gradient_matches_finite_differences(v):
    rl, wall, lag, beta, scale, h = 3.0, 40.0, 0.3, 5.0, 5.5, 1e-6
    val, g_rl, g_v = stop_barrier(rl, v, wall, lag, beta, scale)
    assert val == pytest.approx((wall - rl - lag * v - v * v / (2 * beta)) / scale)
    num_rl = (
        stop_barrier(rl + h, v, wall, lag, beta, scale)[0]
        - stop_barrier(rl - h, v, wall, lag, beta, scale)[0]
    ) / (2 * h)
    num_v = (
        stop_barrier(rl, v + h, wall, lag, beta, scale)[0]
        - stop_barrier(rl, v - h, wall, lag, beta, scale)[0]
    ) / (2 * h)
    assert g_rl == pytest.approx(num_rl, rel=1e-6)
    assert g_v == pytest.approx(num_v, rel=1e-6)


def test_braking_at_beta_raises_h_every_stage_of_the_model():
    """Per stage of the discretised bicycle, braking at beta raises h by tau beta dt / scale."""
    lag, beta, scale, dt = 0.3, 5.0, 5.5, 0.1
    x0 = np.array([0.0, 0.0, 0.0, 19.0])
    n = int(19.0 / (beta * dt))  # stages until the stop
    xs = rollout(x0, np.tile([-beta, 0.0], (n, 1)), dt, VC.wheelbase)
    h = np.array([stop_barrier(x[0], x[3], 50.0, lag, beta, scale)[0] for x in xs])
    assert np.allclose(np.diff(h), lag * beta * dt / scale)


def _selection(z, case=PRECEDING):
    sel = Selection(0.0, np.zeros(2))
    sel.neighbours = [Neighbour(1, case, BarrierConfig().preceding, np.asarray(z, float))]
    return sel


def test_wall_is_below_every_true_stopping_point_in_the_box():
    """For every true state inside the error box, the leader's stopping point is >= W + d0."""
    eps, dt, d0 = np.array([1.5, 1.5, 1.5, 1.5]), 0.1, 5.5
    rng = np.random.default_rng(0)
    for _ in range(200):
        z = np.array([rng.uniform(8, 60), rng.uniform(-1, 1), rng.uniform(0, 20), 0.0])
        sel = _selection(z)
        iv = sel.intervals(np.arange(3) * dt, eps)
        wall = stop_wall(sel, iv, dt, B, d0)
        true = z + rng.uniform(-1, 1, 4) * eps
        stop_point = true[0] + max(true[2], 0.0) ** 2 / (2 * B)
        assert stop_point >= wall + d0 - 1e-9


def test_wall_ignores_crossing_and_rear_vehicles():
    from safe_rmm.control.barrier_config import CROSSING, LANE_REAR

    for case in (CROSSING, LANE_REAR):
        sel = _selection([20.0, 0.0, 5.0, 0.0], case)
        iv = sel.intervals(np.arange(3) * 0.1, (0.0,) * 4)
        assert stop_wall(sel, iv, 0.1, B, 5.5) == np.inf


def test_prepare_adds_one_stop_slot_only_when_a_leader_is_ahead():
    road, bcfg, cfg = highway_road(), BarrierConfig(), MpcConfig()
    m = slot_count(bcfg)
    assert m == bcfg.max_neighbours + 1
    ego = np.array([0.0, road.lanes[1].position(0.0)[1], 0.0, 18.0, 0.0, 0.0])
    ref = Reference(1, 2.0, 20.0)
    ubar = np.zeros((cfg.horizon, 2))
    sel = _selection([30.0, ego[1], 8.0, 0.0])
    sel.origin = ego[:2].copy()
    pd = prepare(ego, ref, sel, ubar, road, cfg, bcfg, VC, m)
    assert pd.active.tolist() == [True, False, False, True]
    assert pd.par[m - 1, 4] == STOP
    eps = bcfg.epsilon[0]
    want = (30.0 - eps) + (8.0 - eps) ** 2 / (2 * B) - (VC.length + bcfg.stop_margin)
    assert pd.iv[m - 1, :, 0] == pytest.approx(np.full(cfg.horizon + 1, want))
    sel.neighbours = []
    pd = prepare(ego, ref, sel, ubar, road, cfg, bcfg, VC, m)
    assert not pd.active.any()
    off = BarrierConfig(stopping=False)
    with pytest.raises(ValueError, match="slots"):
        prepare(ego, ref, sel, ubar, road, cfg, off, VC, m)


def test_recorded_highway_rear_end_is_avoided():
    """ERR^T, seed 3615920396 (keep_lane_max): CAV 2 closed at 13 m/s on the stop-and-go HDV 3
    and rear-ended it at t = 6.95 s when the HDV braked hard (ellipse only). Now it brakes in
    time. The first 9 s are played (the contact was at 6.95 s)."""
    from safe_rmm import make_env
    from safe_rmm.baselines.scripted import KeepLaneMax
    from safe_rmm.control.registry import make_controller

    env0 = make_env("highway", noise="err_t")
    env = make_env("highway", noise="err_t", controller=make_controller("robust_mpc", env0.cfg))
    obs, _ = env.reset(seed=3615920396)
    policy = KeepLaneMax()
    policy.reset(3615920396)
    while env.agents and env.world.time < 9.0:
        obs, *_ = env.step(policy.act(obs))
    assert env.world.time >= 9.0
    assert not env.world.collisions, env.world.collisions
