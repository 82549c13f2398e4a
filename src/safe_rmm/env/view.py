"""What every CAV is handed after a decision period, in one numba call: :func:`agent_view`.

From the instant's :class:`~safe_rmm.env.perception.Percept` and the world it builds the ego
features and the observation (:mod:`safe_rmm.env.observation`), the planner's action masks
(:func:`~safe_rmm.control.planner.action_masks`) and the perception errors on the others
(``infos[agent]["perception_error"]``); :func:`view_constants` gathers the arguments that stay
the same all episode.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from safe_rmm.control.planner import action_masks
from safe_rmm.env.observation import (
    N_EGO,
    PER_OTHER,
    ObservationConfig,
    ego_features,
    lat_scale,
    observe_kernel,
)


@njit(cache=True)
def others_error(error, cav_idx):
    """(n_cav, n - 1, 4): each CAV's error (n_cav, n, 4) on every vehicle but itself, in world
    order (``infos[agent]["perception_error"]``)."""
    m, n = error.shape[0], error.shape[1]
    out = np.empty((m, n - 1, 4))
    for k in range(m):
        out[k, : cav_idx[k]] = error[k, : cav_idx[k]]
        out[k, cav_idx[k] :] = error[k, cav_idx[k] + 1 :]
    return out


def view_constants(
    cfg: ObservationConfig,
    cav_idx,
    is_hdv,
    start_s,
    dest_s,
    lanes,
    stop_s,
    has_signal: bool,
    lane_width: float,
    a_max: float,
    start_offset: float,
    n_actions: int,
) -> tuple:
    """The arguments of :func:`agent_view` from ``cav_idx`` on, which stay the same all
    episode; ``lanes`` is the road's :class:`~safe_rmm.control.lanes.LaneTable`."""
    return (
        cav_idx,
        is_hdv,
        start_s,
        dest_s,
        lanes.speed_limit,
        stop_s,
        has_signal,
        lane_width,
        a_max,
        cfg.n_neighbours,
        cfg.pos_scale,
        cfg.vel_scale,
        cfg.sense_range,
        lanes.left,
        lanes.right,
        lanes.change_lo,
        lanes.change_hi,
        start_offset,
        n_actions,
        lat_scale(cfg),
    )


@njit(cache=True)
def agent_view(
    state,
    truth,
    perceived,
    error,
    s,
    d,
    lane,
    crashed,
    changing,
    time_frac,
    cav_idx,
    is_hdv,
    start_s,
    dest_s,
    speed_limit,
    stop_s,
    has_signal,
    lane_width,
    a_max,
    n_neighbours,
    pos_scale,
    vel_scale,
    sense_range,
    left,
    right,
    change_lo,
    change_hi,
    start_offset,
    n_actions,
    lat,
):
    """Observe: what every CAV is handed after a decision period.

    ``truth`` (n, 4), ``perceived`` (n_cav, n, 4) and ``error`` (n_cav, n, 4) are this instant's
    :class:`~safe_rmm.env.perception.Percept`; the arguments from
    ``cav_idx`` on stay the same all episode (see :func:`view_constants`); the lane facts
    (``speed_limit``, ``stop_s``, ``left``, ``right``, ``change_lo``, ``change_hi``) are
    (n_lanes,) arrays; the remaining arguments are those of :func:`ego_features`,
    :func:`observe` and :func:`~safe_rmm.control.planner.action_masks`.

    Returns:
        progress (n_cav,) route progress; features (n_cav, n_features) float32; masks (n_cav,
        n_actions) int8; others (n_cav, n - 1, 4) the perception error on the other vehicles; slots
        (n_cav, k) the world index observed in each slot (-1: absent).
    """
    m = error.shape[0]
    ego = ego_features(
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
    )
    ego_truth = np.empty((m, 4))
    for k in range(m):
        ego_truth[k] = truth[cav_idx[k]]
    slots = np.empty((m, n_neighbours), dtype=np.int64)
    features = observe_kernel(
        ego_truth,
        cav_idx,
        perceived,
        is_hdv,
        ego,
        n_neighbours,
        pos_scale,
        vel_scale,
        sense_range,
        N_EGO,
        PER_OTHER,
        lat,
        slots,
    )
    masks = np.empty((m, n_actions), dtype=np.int8)
    action_masks(
        masks,
        cav_idx,
        lane,
        s,
        d,
        changing,
        crashed,
        left,
        right,
        change_lo,
        change_hi,
        start_offset,
    )
    return (
        ego[:, 0].copy(),
        features,
        masks,
        others_error(error, cav_idx),
        slots,
    )
