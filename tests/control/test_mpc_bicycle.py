"""The MPC's discretised bicycle: the continuous model's stage, exact Jacobians, rollouts."""

from __future__ import annotations

import numpy as np
import pytest

from safe_rmm.control.mpc_bicycle import rollout, step, step_jac
from safe_rmm.sim.dynamics import VehicleConfig, bicycle_xdot

VC = VehicleConfig()


def test_step_is_the_bicycle_and_its_jacobian_is_exact():
    rng = np.random.default_rng(0)
    for _ in range(10):
        x = np.array([*rng.uniform(-5, 5, 2), rng.uniform(-3, 3), rng.uniform(0.5, 15)])
        u = rng.uniform([-5, -0.5], [3, 0.5])
        fine = x.copy()
        for _ in range(200):  # the continuous model, finely integrated
            fine = fine + 5e-4 * bicycle_xdot(fine, u, VC.wheelbase)
        # second-order scheme (the truth model's): about 1 cm per 0.1 s stage at |phi| = 0.5
        assert step(x, u, 0.1, VC.wheelbase) == pytest.approx(fine, abs=2e-2)
        a, b = step_jac(x, u, 0.1, VC.wheelbase)
        h = 1e-6
        for i in range(4):
            e = np.eye(4)[i] * h
            fd = (step(x + e, u, 0.1, 2.0) - step(x - e, u, 0.1, 2.0)) / (2 * h)
            assert a[:, i] == pytest.approx(fd, abs=1e-6)
        for i in range(2):
            e = np.eye(2)[i] * h
            fd = (step(x, u + e, 0.1, 2.0) - step(x, u - e, 0.1, 2.0)) / (2 * h)
            assert b[:, i] == pytest.approx(fd, abs=1e-6)


def test_rollout_shapes():
    xs = rollout(np.zeros(4), np.zeros((7, 2)), 0.1, 2.0)
    assert xs.shape == (8, 4)


def test_rollout_is_the_stages_in_sequence():
    rng = np.random.default_rng(1)
    x0 = np.array([0.0, 0.0, 0.3, 8.0])
    us = rng.uniform([-5, -0.4], [3, 0.4], (12, 2))
    xs = rollout(x0, us, 0.1, VC.wheelbase)
    x = x0
    for k in range(12):
        x = step(x, us[k], 0.1, VC.wheelbase)
        assert np.array_equal(xs[k + 1], x)
    assert np.array_equal(xs[0], x0)
