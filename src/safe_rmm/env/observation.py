"""Per-CAV observations: exact ego features, then the k nearest others as perceived.

Layout of the float32 vector (``n_features = 12 + 6 k``):

* ego (exact): progress along the route [0..1], remaining distance / 100 m, v / v_limit,
  vx / v_scale, vy / v_scale, a / a_max, cos psi, sin psi, d / lane_width, lane change in progress,
  distance to the stop line / pos_scale (0 where there is none), elapsed time / episode time;
* for each of the k nearest other vehicles by perceived distance within ``sense_range``:
  presence, dx / pos_scale, dy / pos_scale, dvx / v_scale, dvy / v_scale, is_hdv — relative to the
  ego in the world frame, so an error box of half-width e on (x, y, vx, vy) is exactly a box of
  half-width ``e * noise_scale`` on these features. Absent slots are zero.
"""

from __future__ import annotations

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


def n_features(cfg: ObservationConfig) -> int:
    return N_EGO + PER_OTHER * cfg.n_neighbours


def noise_scale(cfg: ObservationConfig) -> np.ndarray:
    """(n_features,) change of each feature per unit error on (x, y, vx, vy); ego entries 0."""
    scale = np.zeros(n_features(cfg), dtype=np.float32)
    per = np.array([0.0, 1 / cfg.pos_scale, 1 / cfg.pos_scale,
                    1 / cfg.vel_scale, 1 / cfg.vel_scale, 0.0], dtype=np.float32)
    scale[N_EGO:] = np.tile(per, cfg.n_neighbours)
    return scale


def observe(cfg: ObservationConfig, ego: np.ndarray, ego_index: np.ndarray,
            perceived: np.ndarray, is_hdv: np.ndarray, ego_extra: np.ndarray) -> np.ndarray:
    """Observations of every CAV, shape (n_cav, n_features), float32.

    Args:
        ego: (n_cav, 4) exact (x, y, vx, vy) of each CAV.
        ego_index: (n_cav,) world index of each CAV.
        perceived: (n_cav, n, 4) perceived (x, y, vx, vy) of every vehicle.
        is_hdv: (n,) 1.0 for HDVs.
        ego_extra: (n_cav, 12) the ego features, already normalised.
    """
    n_cav, n, _ = perceived.shape
    rel = perceived - ego[:, None, :]
    dist = np.hypot(rel[..., 0], rel[..., 1])
    dist[np.arange(n_cav), ego_index] = np.inf
    dist[dist > cfg.sense_range] = np.inf
    k = cfg.n_neighbours
    order = np.argsort(dist, axis=1, kind="stable")[:, :k]
    out = np.zeros((n_cav, n_features(cfg)), dtype=np.float32)
    out[:, :N_EGO] = ego_extra
    rows = np.arange(n_cav)[:, None]
    present = np.isfinite(dist[rows, order])
    block = np.zeros((n_cav, order.shape[1], PER_OTHER))
    block[..., 0] = present
    block[..., 1:3] = rel[rows, order, :2] / cfg.pos_scale
    block[..., 3:5] = rel[rows, order, 2:] / cfg.vel_scale
    block[..., 5] = is_hdv[order]
    block *= present[..., None]
    out[:, N_EGO : N_EGO + PER_OTHER * order.shape[1]] = block.reshape(n_cav, -1)
    return out
