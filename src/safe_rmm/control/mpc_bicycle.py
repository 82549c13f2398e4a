"""The MPC's prediction model: the kinematic bicycle discretised over one stage.

:func:`safe_rmm.sim.dynamics.bicycle_xdot` with the input held over a stage of ``dt`` [s],
integrated like the truth model (constant acceleration, midpoint heading):
``D = v dt + a dt^2 / 2``, ``psi+ = psi + D phi / L``, ``p+ = p + D (cos, sin)(psi + D phi/(2L))``,
``v+ = v + a dt``. States ``x`` = (x, y [m], psi [rad], v [m/s]), inputs ``u`` = (a [m/s^2],
phi [rad]), ``wb`` the wheelbase L [m]; positions are relative to the ego's position at the tick.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def step(x, u, dt, wb):
    """One stage of the discretised bicycle; ``x`` (4,), ``u`` (2,) -> (4,)."""
    v, a, phi = x[3], u[0], u[1]
    dist = v * dt + 0.5 * a * dt * dt
    m = x[2] + 0.5 * dist * phi / wb
    return np.array(
        [x[0] + dist * np.cos(m), x[1] + dist * np.sin(m), x[2] + dist * phi / wb, v + a * dt]
    )


@njit(cache=True)
def step_jac(x, u, dt, wb):
    """Jacobians (A (4, 4), B (4, 2)) of :func:`step`."""
    v, a, phi = x[3], u[0], u[1]
    dist = v * dt + 0.5 * a * dt * dt
    m = x[2] + 0.5 * dist * phi / wb
    c, s = np.cos(m), np.sin(m)
    A, B = np.eye(4), np.zeros((4, 2))
    dm_dd = 0.5 * phi / wb  # dm / d dist
    for row in range(2):
        f, df = (c, -s) if row == 0 else (s, c)
        A[row, 2] = dist * df
        A[row, 3] = dt * (f + dist * df * dm_dd)
        B[row, 0] = 0.5 * dt * dt * (f + dist * df * dm_dd)
        B[row, 1] = dist * df * 0.5 * dist / wb
    A[2, 3] = dt * phi / wb
    B[2, 0] = 0.5 * dt * dt * phi / wb
    B[2, 1] = dist / wb
    B[3, 0] = dt
    return A, B


@njit(cache=True)
def rollout(x0, us, dt, wb):
    """States (N + 1, 4) from ``x0`` under inputs ``us`` (N, 2)."""
    xs = np.empty((us.shape[0] + 1, 4))
    xs[0] = x0
    for k in range(us.shape[0]):
        xs[k + 1] = step(xs[k], us[k], dt, wb)
    return xs
