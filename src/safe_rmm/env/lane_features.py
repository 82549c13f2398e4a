"""The observation's lane block: the free distance ahead on the ego's lane and its neighbours.

:func:`lane_features` gives, for the ego's lane and its left and right neighbours, whether the
lane exists and its free distance ahead now and ``lane_horizon`` seconds on (over ``pos_scale``),
from the perceived states and the exact lane reports; its bound per unit perception error is part
of :func:`safe_rmm.env.observation.noise_scale`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from safe_rmm.env.observation import PER_LANE, ObservationConfig


def lane_features(
    cfg: ObservationConfig,
    ego: np.ndarray,
    ego_index: np.ndarray,
    heading: np.ndarray,
    perceived: np.ndarray,
    on_lane: np.ndarray,
    lanes: np.ndarray,
) -> np.ndarray:
    """The lane block of every CAV's observation, (n_cav, LANES * PER_LANE) float32.

    For lane ``L`` of ``lanes[c]`` (the ego's, its left and right neighbour; -1: none) the
    features are: 1 (the lane exists); the free distance ahead, ``min_j f(D_j)`` over the other
    vehicles reported on ``L``; the same for ``D_j + lane_horizon * V_j``; the distances over
    ``pos_scale``. ``D_j``, ``V_j`` are j's perceived offset and relative speed along the ego
    heading, and ``f(D) = min(D, reach)`` ahead, ``reach * min(1, -D / lane_rear)`` behind
    (``reach`` = ``sense_range``): a vehicle beside the ego closes the lane, one well behind
    does not count. ``f`` is continuous, so a bounded perception error moves each feature by
    at most ``e * noise_scale`` (membership comes from the exact lane reports).

    Args:
        ego: (n_cav, 4) exact (x, y, vx, vy); ego_index: (n_cav,) world indices.
        heading: (n_cav, 2) cos, sin of each ego's heading.
        perceived: (n_cav, n, 4) perceived (x, y, vx, vy) of every vehicle.
        on_lane: (n, n_lanes) bool, the lanes every vehicle is reported on.
        lanes: (n_cav, LANES) int lane ids (-1: no such lane).
    """
    return _lane_kernel(
        ego,
        ego_index,
        heading,
        perceived,
        on_lane,
        lanes,
        cfg.pos_scale,
        cfg.sense_range,
        cfg.lane_rear,
        cfg.lane_horizon,
        PER_LANE,
    )


@njit(cache=True)
def _free(x, reach, rear):
    """The free-distance map ``f`` of :func:`lane_features` [m]."""
    if x >= 0.0:
        return min(x, reach)
    return reach * min(1.0, -x / rear)


@njit(cache=True)
def _lane_kernel(
    ego, ego_index, heading, perceived, on_lane, lanes, pos_scale, reach, rear, horizon, per
):
    """Kernel of :func:`lane_features`."""
    m, n = perceived.shape[0], perceived.shape[1]
    out = np.zeros((m, lanes.shape[1] * per), dtype=np.float32)
    for c in range(m):
        cs, sn = heading[c, 0], heading[c, 1]
        for q in range(lanes.shape[1]):
            ln = lanes[c, q]
            if ln < 0:
                continue
            now, later = reach, reach
            for j in range(n):
                if j == ego_index[c] or not on_lane[j, ln]:
                    continue
                dx, dy = perceived[c, j, 0] - ego[c, 0], perceived[c, j, 1] - ego[c, 1]
                dvx, dvy = perceived[c, j, 2] - ego[c, 2], perceived[c, j, 3] - ego[c, 3]
                along = cs * dx + sn * dy
                now = min(now, _free(along, reach, rear))
                later = min(later, _free(along + horizon * (cs * dvx + sn * dvy), reach, rear))
            out[c, per * q] = 1.0
            out[c, per * q + 1] = now / pos_scale
            out[c, per * q + 2] = later / pos_scale
    return out
