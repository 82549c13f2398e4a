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
  (:func:`~safe_rmm.env.lane_features.lane_features`), each over ``pos_scale``.
* with ``conflict_features`` (on by default under the coordinated action set), for each of the
  k observed vehicles (same slots): it shares a conflict point ahead with the ego, the ego's
  arc-length distance to that point and the vehicle's straight-line distance to it (over
  ``pos_scale``), and its right-of-way intent (1 go .. 0 yield; HDVs 1, they never yield)
  (:mod:`safe_rmm.env.conflicts`).

:func:`safe_rmm.env.view.agent_view` builds everything a CAV is handed at once from the
instant's percept (:mod:`safe_rmm.env.perception`): ego features, observation, action mask,
perception error, in one numba call. This module is the observation's configuration and layout
(block sizes, :func:`noise_scale`); the blocks' kernels are :mod:`safe_rmm.env.base_features`
(the ego and the k nearest others, :func:`~safe_rmm.env.base_features.observe`) and
:mod:`safe_rmm.env.lane_features` (the lane block).
"""

from __future__ import annotations

from typing import Literal

import numpy as np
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
    """Features of :func:`~safe_rmm.env.base_features.observe`: the ego and the k nearest
    others."""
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


def lat_scale(cfg: ObservationConfig) -> float:
    """The across normaliser of the kernels; 0 selects the world frame."""
    return cfg.lat_scale if cfg.frame == "ego" else 0.0
