"""The MPC's nominal plan and the references along it, frozen once per tick.

The nominal inputs are the previous plan advanced by the time since it was made
(:func:`shift_inputs`), clipped and never reversing (:func:`nominal`, which also gives the
speed-dependent steering bound [rad]); :func:`stage_refs` gives the lane points, normals,
lateral references [m] and pursuit headings [rad] along the nominal states, and
:func:`speed_profile` the reference speeds [m/s] and accelerations [m/s^2].
"""

from __future__ import annotations

import numpy as np
from numba import njit

from safe_rmm.control.mpc_bicycle import rollout, step
from safe_rmm.sim.road import lane_point, project_points


@njit(cache=True)
def _smooth_d(s, d0, s0, length):
    u = min(max((s - s0) / length, 0.0), 1.0)
    return d0 * (1.0 - u * u * (3.0 - 2.0 * u))


@njit(cache=True)
def stage_refs(xs, ox, oy, lane, d0, s0, length, pts, cum, offsets, lane_pts, lane_cum):
    """Reference along nominal states ``xs`` (N + 1, 4) (relative to (ox, oy)).

    Returns (N + 1, 6): centre point (cx, cy) relative to the origin, unit normal (nx, ny),
    d_ref at the projection, pursuit heading toward (s + look, d_ref(s + look)).
    """
    n1 = xs.shape[0]
    xy = np.empty((n1, 2))
    xy[:, 0], xy[:, 1] = xs[:, 0] + ox, xs[:, 1] + oy
    sp, _, _ = project_points(xy, lane_pts, lane_cum)
    out = np.empty((n1, 6))
    for k in range(n1):
        cx, cy, h = lane_point(lane, sp[k], 0.0, pts, cum, offsets)
        out[k, 0], out[k, 1] = cx - ox, cy - oy
        out[k, 2], out[k, 3] = -np.sin(h), np.cos(h)
        out[k, 4] = _smooth_d(sp[k], d0, s0, length)
        look = max(6.0, 0.9 * xs[k, 3])
        sl = sp[k] + look
        tx, ty, _ = lane_point(lane, sl, _smooth_d(sl, d0, s0, length), pts, cum, offsets)
        hd = np.arctan2(ty - xy[k, 1], tx - xy[k, 0])
        out[k, 5] = xs[k, 2] + np.arctan2(np.sin(hd - xs[k, 2]), np.cos(hd - xs[k, 2]))
    return out


@njit(cache=True)
def speed_profile(v0, v_ref, n, dt, a_ref, decel):
    """Reference speeds (n + 1,) from ``v0`` at ``a_ref`` toward ``v_ref`` [m/s] (slowing at
    ``decel`` [m/s^2] from above it), and their rates (n,)."""
    v = np.empty(n + 1)
    v[0] = v0
    for k in range(n):
        up = min(v_ref, v[k] + a_ref * dt) if v[k] <= v_ref else v[k]
        v[k + 1] = max(up, v[k] - decel * dt) if v[k] > v_ref else up
    return v, np.diff(v) / dt


@njit(cache=True)
def nominal(x0, ubar, dt, wb, a_min, a_max, lat_accel_max, steer_max):
    """Nominal inputs clipped to [a_min, a_max] (and never reversing), their states, and the
    speed-dependent steering bound; ``ubar`` (N, 2) is modified in place."""
    n = ubar.shape[0]
    for k in range(n):
        ubar[k, 0] = min(max(ubar[k, 0], a_min), a_max)
    xbar = rollout(x0, ubar, dt, wb)
    if xbar[:, 3].min() < 0:  # keep the nominal physical: stop instead of reversing
        for k in range(n):
            ubar[k, 0] = max(ubar[k, 0], -xbar[k, 3] / dt)
            xbar[k + 1] = step(xbar[k], ubar[k], dt, wb)
    phimax = np.empty(n)
    for k in range(n):
        phimax[k] = min(steer_max, lat_accel_max * wb / max(xbar[k, 3], 1.0) ** 2)
    return xbar, phimax


def shift_inputs(us: np.ndarray, frac: float) -> np.ndarray:
    """Previous plan (N, 2) advanced by ``frac`` of a stage (linear interpolation)."""
    return _shift_inputs(np.asarray(us, dtype=float), float(frac))


@njit(cache=True)
def _shift_inputs(us, frac):
    n, out = us.shape[0], np.empty(us.shape)
    for k in range(n):
        nxt = us[min(k + 1, n - 1)]
        for j in range(us.shape[1]):
            out[k, j] = (1.0 - frac) * us[k, j] + frac * nxt[j]
    return out
