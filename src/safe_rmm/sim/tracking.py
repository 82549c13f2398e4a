"""Lane-relative geometry kernels shared by the drivers and the controllers.

* :func:`pursuit_steer`: pure-pursuit steering toward a point ahead on a lane at an offset.
* :func:`lane_leaders`: for every vehicle, the nearest vehicle ahead inside its lane corridor
  (found geometrically, so vehicles on different movements sharing an approach see each other).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from safe_rmm.sim.road import lane_point, nearest_segment, segment_heading


@njit(cache=True, inline="always")
def pursuit_steer(x, y, psi, v, lane, s, d_ref, pts, cum, offsets, wheelbase, steer_max):
    """Steering angle [rad] that drives toward (s + lookahead, d_ref) on ``lane``.

    The lookahead grows with speed (``max(6, 0.9 v)`` m); the command is the pure-pursuit
    curvature ``2 sin(alpha) / L_d`` times the wheelbase (the paper's psi' = v phi / L).
    """
    look = max(6.0, 0.9 * v)
    tx, ty, _ = lane_point(lane, s + look, d_ref, pts, cum, offsets)
    alpha = np.arctan2(ty - y, tx - x) - psi
    alpha = np.arctan2(np.sin(alpha), np.cos(alpha))
    dist = max(np.hypot(tx - x, ty - y), 1e-3)
    phi = 2.0 * wheelbase * np.sin(alpha) / dist
    return min(max(phi, -steer_max), steer_max)


@njit(cache=True)
def lane_leaders(state, lanes, s, lengths, widths, pts, cum, offsets, lane_width, horizon):
    """Nearest vehicle ahead of each vehicle within its lane corridor.

    Args:
        state: (n, >=4) true states (x, y, psi, v, ...).
        lanes, s: (n,) lane id and arc length of each vehicle on its own lane.
        lengths, widths: (n,) body sizes [m].
        lane_width: corridor width [m]; a vehicle counts when its |d| < (lane_width + width) / 2.
        horizon: look-ahead distance [m].

    Returns:
        (leader, gap): (n,) index of the leader (-1 if none) and bumper-to-bumper gap [m]
        (``horizon`` when there is none).
    """
    n = state.shape[0]
    leader = -np.ones(n, dtype=np.int64)
    gap = np.full(n, horizon)
    for i in range(n):
        a, b = offsets[lanes[i]], offsets[lanes[i] + 1]
        for j in range(n):
            if j == i:
                continue
            sj, dj, seg = nearest_segment(state[j, 0], state[j, 1], pts, cum, a, b)  # on i's lane
            ds = sj - s[i]
            if ds <= 0.0 or ds > horizon + lengths[j]:
                continue
            if abs(dj) >= 0.5 * (lane_width + widths[j]):
                continue
            if np.cos(state[j, 2] - segment_heading(pts, seg)) < -0.2:
                continue  # oncoming traffic is not a leader
            g = ds - 0.5 * (lengths[i] + lengths[j])
            if g < gap[i]:
                gap[i] = g
                leader[i] = j
    return leader, gap


@njit(cache=True)
def idm_accel(v, v_lead, gap, v0, a_max, b_comf, headway, s0, delta, has_leader):
    """Intelligent Driver Model acceleration [m/s^2] (Treiber et al. 2000)."""
    free = 1.0 - (max(v, 0.0) / max(v0, 0.1)) ** delta
    if not has_leader:
        return a_max * free
    s_star = s0 + max(0.0, v * headway + v * (v - v_lead) / (2.0 * np.sqrt(a_max * b_comf)))
    return a_max * (free - (s_star / max(gap, 0.1)) ** 2)
