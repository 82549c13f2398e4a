"""Per-CAV observations: exact ego features, then the k nearest others as perceived.

Layout of the float32 vector (``n_features = 12 + 6 k``):

* ego (exact): progress along the route [0..1], remaining distance / 100 m, v / v_limit,
  vx / v_scale, vy / v_scale, a / a_max, cos psi, sin psi, d / lane_width, lane change in progress,
  distance to the stop line / pos_scale (0 where there is none), elapsed time / episode time;
* for each of the k nearest other vehicles by perceived distance within ``sense_range``:
  presence, dx / pos_scale, dy / pos_scale, dvx / v_scale, dvy / v_scale, is_hdv — relative to the
  ego in the world frame, so an error box of half-width e on (x, y, vx, vy) is exactly a box of
  half-width ``e * noise_scale`` on these features. Absent slots are zero.
  With ``frame = "ego"`` the offsets are turned into the ego's heading frame (along, across)
  and the across offset is divided by ``lat_scale`` instead, so that a lane apart is a clear
  signal (3.75 m is 0.075 of ``pos_scale``). The rotated box is enclosed by the box of
  half-width ``sqrt(2) e`` per axis, which :func:`noise_scale` then reports.
* with ``lane_features``, for the ego's lane and its left and right neighbours (in that order):
  the lane exists, its free distance ahead now and in ``lane_horizon`` seconds
  (:func:`lane_features`), each over ``pos_scale``.
* with ``conflict_features`` (on by default under the coordinated action set), for each of the
  k observed vehicles (same slots): it shares a conflict point ahead with the ego, the ego's
  arc-length distance to that point and the vehicle's straight-line distance to it (over
  ``pos_scale``), and its right-of-way intent (1 go .. 0 yield; HDVs 1, they never yield)
  (:mod:`safe_rmm.env.conflicts`).

:func:`safe_rmm.env.view.agent_view` builds everything a CAV is handed at once from the
instant's percept (:mod:`safe_rmm.env.perception`): ego features, observation, action mask,
perception error, in one numba call; :func:`observe` is its
observation part on its own.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from numba import njit
from pydantic import Field

from safe_rmm.config import Frozen

N_EGO = 12
PER_OTHER = 6


class ObservationConfig(Frozen):
    n_neighbours: int = Field(5, ge=1, le=16, description="k nearest other vehicles observed")
    pos_scale: float = Field(50.0, gt=0, description="position normaliser [m]")
    vel_scale: float = Field(20.0, gt=0, description="velocity normaliser [m/s]")
    sense_range: float = Field(100.0, gt=0, description="vehicles farther are not observed [m]")
    frame: Literal["world", "ego"] = Field(
        "world",
        description="frame of the other vehicles' offsets: world axes, or the ego heading's",
    )
    lat_scale: float = Field(5.0, gt=0, description="across offset normaliser in the ego frame [m]")
    lane_features: bool = Field(
        True,
        description="add the free distance ahead on the ego's "
        "lane and on its left and right neighbours",
    )
    lane_rear: float = Field(
        20.0,
        gt=0,
        description="a vehicle this far behind on a lane no longer shortens its free distance [m]",
    )
    lane_horizon: float = Field(
        2.0,
        ge=0,
        description="look-ahead of the second free distance, at constant relative speed [s]",
    )
    conflict_features: bool = Field(
        False,
        description="add the conflict block (shared "
        "conflict ahead, distances to it, intent) per observed "
        "vehicle; on by default under planner.action_set = "
        "coordinated",
    )


LANES = 3  # the ego's lane, its left and its right neighbour
PER_LANE = 3  # exists, free distance ahead now, in lane_horizon seconds
PER_CONFLICT = 4  # shares a conflict ahead, ego distance, its distance, its intent


def n_base(cfg: ObservationConfig) -> int:
    """Features of :func:`observe`: the ego and the k nearest others."""
    return N_EGO + PER_OTHER * cfg.n_neighbours


def n_lane_end(cfg: ObservationConfig) -> int:
    """End of the lane block (the start of the conflict block)."""
    return n_base(cfg) + (LANES * PER_LANE if cfg.lane_features else 0)


def n_features(cfg: ObservationConfig) -> int:
    return n_lane_end(cfg) + (PER_CONFLICT * cfg.n_neighbours if cfg.conflict_features else 0)


def noise_scale(cfg: ObservationConfig) -> np.ndarray:
    """(n_features,) change of each feature per unit error on (x, y, vx, vy); ego entries 0."""
    scale = np.zeros(n_features(cfg), dtype=np.float32)
    r, lat = (np.sqrt(2.0), cfg.lat_scale) if cfg.frame == "ego" else (1.0, cfg.pos_scale)
    per = np.array(
        [0.0, r / cfg.pos_scale, r / lat, r / cfg.vel_scale, r / cfg.vel_scale, 0.0],
        dtype=np.float32,
    )
    scale[N_EGO : n_base(cfg)] = np.tile(per, cfg.n_neighbours)
    if cfg.lane_features:
        # the along offset moves by at most sqrt(2) e (e on x and on y), its prediction by
        # sqrt(2) e (1 + horizon); the free-distance map is max(1, reach / rear)-Lipschitz
        lip = np.sqrt(2.0) * max(1.0, cfg.sense_range / cfg.lane_rear) / cfg.pos_scale
        lane = np.array([0.0, lip, lip * (1.0 + cfg.lane_horizon)], dtype=np.float32)
        scale[n_base(cfg) : n_lane_end(cfg)] = np.tile(lane, LANES)
    if cfg.conflict_features:
        # only the vehicle's straight-line distance to the point is perceived; a distance is
        # 1-Lipschitz in the position, whose error has norm at most sqrt(2) e
        per_c = np.array([0.0, 0.0, np.sqrt(2.0) / cfg.pos_scale, 0.0], dtype=np.float32)
        scale[n_lane_end(cfg) :] = np.tile(per_c, cfg.n_neighbours)
    return scale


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


def lat_scale(cfg: ObservationConfig) -> float:
    """The across normaliser of the kernels; 0 selects the world frame."""
    return cfg.lat_scale if cfg.frame == "ego" else 0.0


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
    """The exact ego features (n_cav, N_EGO) in the order of the module docstring; column 0 is
    the route progress in [0, 1]. ``state`` (n, 6), ``s``, ``d``, ``lane`` (n,) are the world's;
    ``start_s``, ``dest_s`` (n_cav,) [m]; ``speed_limit``, ``stop_s`` (n_lanes,)."""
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
