"""Vehicle dynamics: the paper's kinematic bicycle, and the richer truth model around it.

The controller model (paper Eq. VehicleDynamics) is ``x' = f(x) + g(x) u`` with state
``x = (p_x, p_y, psi, v)`` [m, m, rad, m/s] and input ``u = (a, phi)`` [m/s^2, rad]:

    p_x' = v cos(psi),  p_y' = v sin(psi),  psi' = v phi / L,  v' = a,   L = l_f + l_r.

The truth model wraps the same equations with what the controller does not know: first-order
actuator lag on acceleration and steering, and limits on acceleration, jerk, steering angle and
steering rate; speed never goes negative (no reversing). It is integrated at a physics substep
(<= 0.01 s) by :func:`advance`, a numba kernel that also checks collisions at every substep.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from pydantic import Field, model_validator

from safe_rmm.config import Frozen

BODY_LENGTH, BODY_WIDTH = 4.5, 1.8
"""Default body size of every vehicle [m] (``VehicleConfig.length``, ``width``)."""


class VehicleConfig(Frozen):
    """Physical parameters and actuator limits of every vehicle (SI units)."""

    length: float = Field(BODY_LENGTH, gt=0, description="body length [m]")
    width: float = Field(BODY_WIDTH, gt=0, description="body width [m]")
    wheelbase: float = Field(2.0, gt=0, description="l_f + l_r [m] (paper: 1 + 1)")
    a_max: float = Field(3.924, gt=0, description="max acceleration [m/s^2] (0.4 g)")
    a_min: float = Field(-5.886, lt=0, description="max braking, negative [m/s^2] (-0.6 g)")
    jerk_max: float = Field(40.0, gt=0, description="|da/dt| limit [m/s^3]")
    steer_max: float = Field(0.6, gt=0, le=1.2, description="|phi| limit [rad]")
    steer_rate_max: float = Field(1.5, gt=0, description="|dphi/dt| limit [rad/s]")
    accel_lag: float = Field(0.1, ge=0, description="first-order acceleration lag [s]")
    steer_lag: float = Field(0.05, ge=0, description="first-order steering lag [s]")
    v_max: float = Field(25.0, gt=0, description="top speed of the truth model [m/s]")

    @model_validator(mode="after")
    def _check(self) -> VehicleConfig:
        if self.wheelbase >= self.length:
            raise ValueError("wheelbase must be shorter than length")
        return self

    def truth_params(self) -> np.ndarray:
        """Packed float64 parameters for :func:`advance`, shape (9,)."""
        return np.array(
            [
                self.wheelbase,
                self.a_max,
                self.a_min,
                self.jerk_max,
                self.steer_max,
                self.steer_rate_max,
                self.accel_lag,
                self.steer_lag,
                self.v_max,
            ],
            dtype=np.float64,
        )


def bicycle_f(x: np.ndarray) -> np.ndarray:
    """Drift f(x) of the kinematic bicycle; ``x`` shape (..., 4) -> (..., 4)."""
    out = np.zeros_like(x)
    out[..., 0] = x[..., 3] * np.cos(x[..., 2])
    out[..., 1] = x[..., 3] * np.sin(x[..., 2])
    return out


def bicycle_g(x: np.ndarray, wheelbase: float) -> np.ndarray:
    """Input matrix g(x); ``x`` shape (..., 4) -> (..., 4, 2), columns (a, phi)."""
    out = np.zeros(x.shape[:-1] + (4, 2))
    out[..., 2, 1] = x[..., 3] / wheelbase
    out[..., 3, 0] = 1.0
    return out


def bicycle_xdot(x: np.ndarray, u: np.ndarray, wheelbase: float) -> np.ndarray:
    """``f(x) + g(x) u`` for ``x`` (..., 4) and ``u`` (..., 2)."""
    return bicycle_f(x) + np.einsum("...ij,...j->...i", bicycle_g(x, wheelbase), u)


@njit(cache=True)
def _lag_step(value, command, lag, rate_max, lo, hi, dt):
    """One substep of a rate-limited first-order lag toward the clipped command."""
    target = min(max(command, lo), hi)
    if lag > 0.0:
        rate = (target - value) / lag
    else:
        rate = (target - value) / dt
    rate = min(max(rate, -rate_max), rate_max)
    new = value + rate * dt
    if (target - value) * (target - new) < 0.0:  # never overshoot the target
        new = target
    return new


@njit(cache=True)
def truth_substep(state, i, a_cmd, phi_cmd, params, dt):
    """Advance vehicle ``i`` of ``state`` (n, 6: x, y, psi, v, a, phi) by ``dt`` in place.

    Actuators first (lag and limits), then the bicycle with the actual (a, phi), integrated with
    constant acceleration and midpoint heading over the substep; the speed stops at 0 and at
    ``v_max`` exactly instead of crossing them. ``params`` (9,) is
    :meth:`VehicleConfig.truth_params`; the arithmetic is :func:`truth_update`'s.
    """
    wb, a_max, a_min, jerk, s_max, s_rate, a_lag, s_lag, v_max = (
        params[0],
        params[1],
        params[2],
        params[3],
        params[4],
        params[5],
        params[6],
        params[7],
        params[8],
    )
    (state[i, 0], state[i, 1], state[i, 2], state[i, 3], state[i, 4], state[i, 5]) = truth_update(
        state[i, 0],
        state[i, 1],
        state[i, 2],
        state[i, 3],
        state[i, 4],
        state[i, 5],
        a_cmd,
        phi_cmd,
        wb,
        a_max,
        a_min,
        jerk,
        s_max,
        s_rate,
        a_lag,
        s_lag,
        v_max,
        dt,
    )


@njit(cache=True)
def truth_update(
    x,
    y,
    psi,
    v0,
    a_prev,
    phi_prev,
    a_cmd,
    phi_cmd,
    wb,
    a_max,
    a_min,
    jerk,
    s_max,
    s_rate,
    a_lag,
    s_lag,
    v_max,
    dt,
):
    """:func:`truth_substep` on scalars (no arrays, so that the per-vehicle inner loop of the
    physics carries no reference counting): the new (x, y, psi, v, a, phi)."""
    a = _lag_step(a_prev, a_cmd, a_lag, jerk, a_min, a_max, dt)
    phi = _lag_step(phi_prev, phi_cmd, s_lag, s_rate, -s_max, s_max, dt)
    v1 = v0 + a * dt
    tau = dt
    if v1 < 0.0:  # stops within the substep
        tau = v0 / -a if a < 0.0 else 0.0
        v1 = 0.0
    elif v1 > v_max:
        tau = (v_max - v0) / a if a > 0.0 else 0.0
        v1 = v_max
    dist = v0 * tau + 0.5 * a * tau * tau + v1 * (dt - tau)
    dpsi = dist * phi / wb
    psi_mid = psi + 0.5 * dpsi
    return (
        x + dist * np.cos(psi_mid),
        y + dist * np.sin(psi_mid),
        psi + dpsi,
        v1,
        a if (v1 > 0.0 or a > 0.0) else 0.0,
        phi,
    )
