"""Truth model (``truth_substep``) against closed forms, and the controller's bicycle model."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from safe_rmm.sim.dynamics import (
    VehicleConfig,
    bicycle_f,
    bicycle_g,
    bicycle_xdot,
    truth_substep,
)

DT = 0.01
X, Y, PSI, V, ACC, PHI = range(6)


def ideal(**kw) -> VehicleConfig:
    """An ideal actuator: no lag, huge jerk and steering-rate limits."""
    base = dict(accel_lag=0.0, steer_lag=0.0, jerk_max=1e9, steer_rate_max=1e9)
    base.update(kw)
    return VehicleConfig(**base)


def simulate(cfg: VehicleConfig, state0, a_cmd, phi_cmd, n_steps: int, dt: float = DT):
    """Run one vehicle for ``n_steps`` substeps; returns the (n_steps + 1, 6) trajectory.

    ``a_cmd`` / ``phi_cmd`` may be scalars or callables of the step index.
    """
    params = cfg.truth_params()
    state = np.asarray(state0, dtype=np.float64).reshape(1, 6).copy()
    traj = np.empty((n_steps + 1, 6))
    traj[0] = state[0]
    for k in range(n_steps):
        a = a_cmd(k) if callable(a_cmd) else a_cmd
        p = phi_cmd(k) if callable(phi_cmd) else phi_cmd
        truth_substep(state, 0, float(a), float(p), params, dt)
        traj[k + 1] = state[0]
    return traj


def test_truth_params_layout():
    cfg = VehicleConfig(
        wheelbase=2.5,
        a_max=3.0,
        a_min=-6.0,
        jerk_max=11.0,
        steer_max=0.5,
        steer_rate_max=1.1,
        accel_lag=0.2,
        steer_lag=0.07,
        v_max=30.0,
    )
    np.testing.assert_array_equal(
        cfg.truth_params(), [2.5, 3.0, -6.0, 11.0, 0.5, 1.1, 0.2, 0.07, 30.0]
    )


def test_vehicle_config_rejects_wheelbase_longer_than_body():
    with pytest.raises(ValueError, match="wheelbase"):
        VehicleConfig(length=2.0, wheelbase=2.5)


@pytest.mark.parametrize("psi", [0.0, 0.7, -2.0])
def test_constant_speed_straight_line(psi):
    v, n = 12.0, 500
    traj = simulate(ideal(), [1.0, -2.0, psi, v, 0.0, 0.0], 0.0, 0.0, n)
    t = np.arange(n + 1) * DT
    np.testing.assert_allclose(traj[:, X], 1.0 + v * t * np.cos(psi), atol=1e-9)
    np.testing.assert_allclose(traj[:, Y], -2.0 + v * t * np.sin(psi), atol=1e-9)
    np.testing.assert_allclose(traj[:, PSI], psi, atol=1e-12)
    np.testing.assert_allclose(traj[:, V], v, atol=1e-12)


@pytest.mark.parametrize(("v0", "decel"), [(10.0, 5.0), (7.3, 2.1), (20.0, 5.886)])
def test_braking_distance_and_full_stop(v0, decel):
    cfg = ideal()
    t_stop = v0 / decel
    n = int(np.ceil(t_stop / DT)) + 200  # keep braking well after the stop
    traj = simulate(cfg, [0.0, 0.0, 0.0, v0, -decel, 0.0], -decel, 0.0, n)
    assert np.all(traj[:, V] >= 0.0)
    assert np.all(np.diff(traj[:, X]) >= 0.0), "the vehicle must never reverse"
    # stops exactly at v0^2 / (2 |a|), also when the stop falls inside a substep
    assert traj[-1, X] == pytest.approx(v0**2 / (2 * decel), abs=1e-9)
    assert traj[-1, V] == 0.0
    # before the stop it follows x = v0 t - a t^2 / 2
    t = np.arange(n + 1) * DT
    moving = t < t_stop
    np.testing.assert_allclose(
        traj[moving, X], v0 * t[moving] - 0.5 * decel * t[moving] ** 2, atol=1e-9
    )
    # and it reaches standstill at the first substep after t_stop
    first_zero = int(np.argmax(traj[:, V] == 0.0))
    assert first_zero == int(np.ceil(t_stop / DT - 1e-9))
    assert np.all(traj[first_zero:, X] == traj[-1, X])


def test_braking_with_lag_never_reverses():
    cfg = VehicleConfig()  # default lag and jerk limit
    traj = simulate(cfg, [0.0, 0.0, 0.0, 3.0, 0.0, 0.0], cfg.a_min, 0.0, 400)
    assert np.all(traj[:, V] >= 0.0)
    assert np.all(np.diff(traj[:, X]) >= 0.0)
    assert traj[-1, V] == 0.0
    # after the stop the reported acceleration is zero, not the braking command
    assert traj[-1, ACC] == 0.0


def fit_circle(xy: np.ndarray) -> tuple[np.ndarray, float]:
    """Algebraic least-squares circle fit (Kasa): centre, radius."""
    a = np.column_stack([2 * xy[:, 0], 2 * xy[:, 1], np.ones(len(xy))])
    b = (xy**2).sum(axis=1)
    (cx, cy, c), *_ = np.linalg.lstsq(a, b, rcond=None)
    return np.array([cx, cy]), float(np.sqrt(c + cx * cx + cy * cy))


@pytest.mark.parametrize(
    ("phi", "v", "wheelbase"), [(0.3, 5.0, 2.0), (-0.15, 10.0, 2.7), (0.55, 3.0, 2.0)]
)
def test_turning_radius(phi, v, wheelbase):
    cfg = ideal(wheelbase=wheelbase)
    radius = wheelbase / abs(phi)
    n = int(np.ceil(1.5 * 2 * np.pi * radius / v / DT))  # 1.5 laps
    traj = simulate(cfg, [0.0, 0.0, 0.0, v, 0.0, phi], 0.0, phi, n)
    xy = traj[:, :2]
    centre, r_fit = fit_circle(xy)
    # the circle of psi' = v phi / L starting at the origin heading +x
    expected_centre = np.array([0.0, np.sign(phi) * radius])
    assert r_fit == pytest.approx(radius, rel=1e-4)
    np.testing.assert_allclose(centre, expected_centre, atol=1e-4 * radius)
    dist = np.linalg.norm(xy - expected_centre, axis=1)
    np.testing.assert_allclose(dist, radius, rtol=1e-4)
    # heading rate v phi / L
    t = np.arange(n + 1) * DT
    np.testing.assert_allclose(traj[:, PSI], v * phi / wheelbase * t, atol=1e-9)


@pytest.mark.parametrize("a_cmd", [2.0, -3.0])
def test_first_order_accel_lag(a_cmd):
    tau = 0.1

    def max_error(dt: float) -> float:
        cfg = VehicleConfig(accel_lag=tau, jerk_max=1e9, v_max=100.0)
        n = int(round(1.0 / dt))
        traj = simulate(cfg, [0.0, 0.0, 0.0, 10.0, 0.0, 0.0], a_cmd, 0.0, n, dt)
        t = np.arange(n + 1) * dt
        return float(np.max(np.abs(traj[:, ACC] - a_cmd * (1 - np.exp(-t / tau)))))

    err = max_error(DT)
    # O(dt): explicit Euler on a' = (a_cmd - a) / tau has max error ~ |a_cmd| dt / (2 e tau)
    assert err <= abs(a_cmd) * DT / tau
    # and the error really is first order in dt (halving dt halves it)
    ratio = err / max_error(DT / 2)
    assert 1.7 < ratio < 2.3
    # the steady state is the command
    cfg = VehicleConfig(accel_lag=tau, jerk_max=1e9, v_max=100.0)
    traj = simulate(cfg, [0.0, 0.0, 0.0, 10.0, 0.0, 0.0], a_cmd, 0.0, 150)
    assert traj[-1, ACC] == pytest.approx(a_cmd, abs=1e-3)


def test_first_order_steer_lag():
    tau, phi_cmd = 0.05, 0.2
    cfg = VehicleConfig(steer_lag=tau, steer_rate_max=1e9)
    n = 50
    traj = simulate(cfg, [0.0, 0.0, 0.0, 5.0, 0.0, 0.0], 0.0, phi_cmd, n)
    t = np.arange(n + 1) * DT
    err = np.max(np.abs(traj[:, PHI] - phi_cmd * (1 - np.exp(-t / tau))))
    assert err <= phi_cmd * DT / tau


@pytest.mark.parametrize("lag", [0.0, 0.1])
def test_jerk_limit(lag):
    jerk = 8.0
    cfg = VehicleConfig(accel_lag=lag, jerk_max=jerk, v_max=100.0)
    cmds = [cfg.a_max, cfg.a_min, 0.0, cfg.a_max]

    def a_cmd(k):
        return cmds[(k // 200) % len(cmds)]

    traj = simulate(cfg, [0.0, 0.0, 0.0, 20.0, 0.0, 0.0], a_cmd, 0.0, 800)
    da = np.abs(np.diff(traj[:, ACC]))
    assert np.all(da <= jerk * DT * (1 + 1e-9))
    if lag == 0.0:
        # the limit is active (not trivially respected): the first steps ramp at the limit
        assert da[0] == pytest.approx(jerk * DT)
    assert np.all(traj[:, ACC] <= cfg.a_max + 1e-12)
    assert np.all(traj[:, ACC] >= cfg.a_min - 1e-12)
    # each command level is approached monotonically, without overshoot, and reached
    for block, target in enumerate(cmds):
        seg = traj[200 * block : 200 * block + 201, ACC]
        step = np.diff(seg) * np.sign(target - seg[0])
        assert np.all(step >= -1e-12)
        assert np.all((seg - target) * (seg[0] - target) >= -1e-12)
        assert seg[-1] == pytest.approx(target, abs=1e-9 if lag == 0 else 1e-3)


@pytest.mark.parametrize("lag", [0.0, 0.05])
def test_steering_rate_and_angle_limits(lag):
    rate = 0.8
    cfg = VehicleConfig(steer_lag=lag, steer_rate_max=rate, steer_max=0.5)

    def phi_cmd(k):
        return (1.0, -1.0, 0.3)[(k // 150) % 3]  # beyond steer_max on purpose

    traj = simulate(cfg, [0.0, 0.0, 0.0, 5.0, 0.0, 0.0], 0.0, phi_cmd, 450)
    dphi = np.abs(np.diff(traj[:, PHI]))
    assert np.all(dphi <= rate * DT * (1 + 1e-9))
    assert np.all(np.abs(traj[:, PHI]) <= cfg.steer_max + 1e-12)
    if lag == 0.0:
        assert dphi[0] == pytest.approx(rate * DT)
    for block, target in enumerate((cfg.steer_max, -cfg.steer_max, 0.3)):
        seg = traj[150 * block : 150 * block + 151, PHI]
        assert np.all((seg - target) * (seg[0] - target) >= -1e-12), "no overshoot"
        assert seg[-1] == pytest.approx(target, abs=1e-9 if lag == 0 else 1e-3)


def test_accel_command_clipped_to_limits():
    cfg = ideal()
    up = simulate(cfg, [0.0, 0.0, 0.0, 5.0, 0.0, 0.0], 100.0, 0.0, 3)
    down = simulate(cfg, [0.0, 0.0, 0.0, 5.0, 0.0, 0.0], -100.0, 0.0, 3)
    np.testing.assert_allclose(up[1:, ACC], cfg.a_max)
    np.testing.assert_allclose(down[1:, ACC], cfg.a_min)


def test_v_max_cap_exact():
    cfg = ideal(v_max=15.0)
    v0, a = 13.0, cfg.a_max
    n = 300
    traj = simulate(cfg, [0.0, 0.0, 0.0, v0, a, 0.0], a, 0.0, n)
    assert np.all(traj[:, V] <= cfg.v_max)
    assert traj[-1, V] == cfg.v_max
    # x(t): constant acceleration up to t* = (v_max - v0) / a, then constant v_max
    t = np.arange(n + 1) * DT
    t_star = (cfg.v_max - v0) / a
    x_exact = np.where(
        t < t_star,
        v0 * t + 0.5 * a * t**2,
        v0 * t_star + 0.5 * a * t_star**2 + cfg.v_max * (t - t_star),
    )
    np.testing.assert_allclose(traj[:, X], x_exact, atol=1e-9)


def test_substep_moves_only_vehicle_i():
    cfg = VehicleConfig()
    state = np.array([[0.0, 0.0, 0.0, 5.0, 0.0, 0.0], [10.0, 3.0, 1.0, 7.0, 1.0, 0.1]])
    before = state.copy()
    truth_substep(state, 1, 2.0, 0.2, cfg.truth_params(), DT)
    np.testing.assert_array_equal(state[0], before[0])
    assert not np.array_equal(state[1], before[1])


def test_bicycle_xdot_hand_computation():
    wb = 2.0
    x = np.array([1.0, 2.0, 0.3, 5.0])
    u = np.array([1.5, 0.1])
    expected = np.array([5.0 * np.cos(0.3), 5.0 * np.sin(0.3), 5.0 * 0.1 / wb, 1.5])
    np.testing.assert_allclose(bicycle_xdot(x, u, wb), expected, rtol=1e-14)
    np.testing.assert_allclose(bicycle_f(x) + bicycle_g(x, wb) @ u, expected, rtol=1e-14)
    np.testing.assert_allclose(bicycle_f(x), [5.0 * np.cos(0.3), 5.0 * np.sin(0.3), 0.0, 0.0])
    g = bicycle_g(x, wb)
    np.testing.assert_array_equal(g, [[0, 0], [0, 0], [0, 5.0 / wb], [1, 0]])


def test_bicycle_xdot_batched():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(3, 5, 4))
    u = rng.normal(size=(3, 5, 2))
    wb = 2.7
    out = bicycle_xdot(x, u, wb)
    assert out.shape == (3, 5, 4)
    for idx in np.ndindex(3, 5):
        px, py, psi, v = x[idx]
        a, phi = u[idx]
        np.testing.assert_allclose(
            out[idx], [v * np.cos(psi), v * np.sin(psi), v * phi / wb, a], rtol=1e-12, atol=1e-14
        )


@pytest.mark.parametrize("seed", range(3))
def test_ideal_truth_matches_bicycle_ode(seed):
    """With ideal actuators and no saturation the truth model integrates the controller model."""
    rng = np.random.default_rng(seed)
    cfg = ideal(v_max=100.0)
    a, phi = rng.uniform(-1.0, 1.0), rng.uniform(-0.3, 0.3)
    x0 = np.array([rng.normal(), rng.normal(), rng.uniform(-np.pi, np.pi), rng.uniform(8, 12)])
    n = 300
    traj = simulate(cfg, [*x0, a, phi], a, phi, n)
    sol = solve_ivp(
        lambda _t, x: bicycle_xdot(x, np.array([a, phi]), cfg.wheelbase),
        (0.0, n * DT),
        x0,
        rtol=1e-10,
        atol=1e-10,
    )
    np.testing.assert_allclose(traj[-1, :4], sol.y[:, -1], atol=1e-3)
