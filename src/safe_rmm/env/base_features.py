"""The observation's base block: the exact ego features and the k nearest others as perceived.

:func:`ego_features` is the ego part (exact, in the order of :mod:`safe_rmm.env.observation`'s
module docstring) and :func:`observe` the k nearest other vehicles by perceived distance, relative
to the ego (:func:`observe_kernel`, the numba kernel that :func:`safe_rmm.env.view.agent_view`
calls in its one call). The layout and the configuration are :mod:`safe_rmm.env.observation`'s.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from safe_rmm.env.observation import N_EGO, PER_OTHER, ObservationConfig, lat_scale


def observe(
    cfg: ObservationConfig,
    ego: np.ndarray,
    ego_index: np.ndarray,
    perceived: np.ndarray,
    is_hdv: np.ndarray,
    ego_extra: np.ndarray,
) -> np.ndarray:
    """Observations of every CAV, shape (n_cav, n_features), float32.

    Args:
        ego: (n_cav, 4) exact (x, y, vx, vy) of each CAV.
        ego_index: (n_cav,) world index of each CAV.
        perceived: (n_cav, n, 4) perceived (x, y, vx, vy) of every vehicle.
        is_hdv: (n,) 1.0 for HDVs.
        ego_extra: (n_cav, 12) the ego features, already normalised.
    """
    slots = np.empty((len(ego_index), cfg.n_neighbours), dtype=np.int64)
    return observe_kernel(
        ego,
        ego_index,
        perceived,
        is_hdv,
        ego_extra,
        cfg.n_neighbours,
        cfg.pos_scale,
        cfg.vel_scale,
        cfg.sense_range,
        N_EGO,
        PER_OTHER,
        lat_scale(cfg),
        slots,
    )


@njit(cache=True)
def observe_kernel(
    ego,
    ego_index,
    perceived,
    is_hdv,
    ego_extra,
    k,
    pos_scale,
    vel_scale,
    sense,
    n_ego,
    per,
    lat,
    slots,
):
    """Kernel of :func:`observe`: stable insertion sort by perceived distance, then the k
    nearest as relative features (absent slots zero); ``lat > 0``: the ego frame, with the
    across offset over ``lat`` (the ego's cos, sin are ``ego_extra`` columns 6, 7).
    ``slots`` (n_cav, k) receives the world index in each slot (-1: absent)."""
    slots[:] = -1
    n_cav, n = perceived.shape[0], perceived.shape[1]
    kk = min(k, n)
    out = np.zeros((n_cav, n_ego + per * k), dtype=np.float32)
    dist = np.empty(n)
    order = np.empty(n, dtype=np.int64)
    for c in range(n_cav):
        for j in range(n_ego):
            out[c, j] = ego_extra[c, j]
        for j in range(n):
            dj = np.hypot(perceived[c, j, 0] - ego[c, 0], perceived[c, j, 1] - ego[c, 1])
            if j == ego_index[c] or dj > sense:
                dj = np.inf
            dist[j] = dj
            # stable insertion sort by distance
            q = j
            while q > 0 and dist[order[q - 1]] > dj:
                order[q] = order[q - 1]
                q -= 1
            order[q] = j
        for r in range(kk):
            j = order[r]
            pres = 1.0 if np.isfinite(dist[j]) else 0.0
            if pres > 0.0:
                slots[c, r] = j
            base = n_ego + per * r
            out[c, base] = pres
            dx, dy = perceived[c, j, 0] - ego[c, 0], perceived[c, j, 1] - ego[c, 1]
            dvx, dvy = perceived[c, j, 2] - ego[c, 2], perceived[c, j, 3] - ego[c, 3]
            if lat > 0.0:
                cs, sn = ego_extra[c, 6], ego_extra[c, 7]
                out[c, base + 1] = (cs * dx + sn * dy) / pos_scale * pres
                out[c, base + 2] = (-sn * dx + cs * dy) / lat * pres
                out[c, base + 3] = (cs * dvx + sn * dvy) / vel_scale * pres
                out[c, base + 4] = (-sn * dvx + cs * dvy) / vel_scale * pres
            else:
                out[c, base + 1] = dx / pos_scale * pres
                out[c, base + 2] = dy / pos_scale * pres
                out[c, base + 3] = dvx / vel_scale * pres
                out[c, base + 4] = dvy / vel_scale * pres
            out[c, base + 5] = is_hdv[j] * pres
    return out


@njit(cache=True)
def ego_features(
    state,
    s,
    d,
    lane,
    cav_idx,
    start_s,
    dest_s,
    changing,
    speed_limit,
    stop_s,
    has_signal,
    lane_width,
    pos_scale,
    vel_scale,
    a_max,
    time_frac,
):
    """The exact ego features (n_cav, N_EGO) in the order of :mod:`safe_rmm.env.observation`'s
    module docstring; column 0 is the route progress in [0, 1]. ``state`` (n, 6), ``s``, ``d``,
    ``lane`` (n,) are the world's; ``start_s``, ``dest_s`` (n_cav,) [m]; ``speed_limit``,
    ``stop_s`` (n_lanes,)."""
    m = cav_idx.shape[0]
    out = np.empty((m, N_EGO))
    for k in range(m):
        i, ln = cav_idx[k], lane[cav_idx[k]]
        v, cos, sin = state[i, 3], np.cos(state[i, 2]), np.sin(state[i, 2])
        out[k, 0] = min(max((s[i] - start_s[k]) / (dest_s[k] - start_s[k]), 0.0), 1.0)
        out[k, 1] = (dest_s[k] - s[i]) / 100.0
        out[k, 2] = v / speed_limit[ln]
        out[k, 3], out[k, 4] = v * cos / vel_scale, v * sin / vel_scale
        out[k, 5] = state[i, 4] / a_max
        out[k, 6], out[k, 7] = cos, sin
        out[k, 8] = d[i] / lane_width
        out[k, 9] = 1.0 if changing[k] else 0.0
        out[k, 10] = max(stop_s[ln] - s[i], 0.0) / pos_scale if has_signal else 0.0
        out[k, 11] = time_frac
    return out
