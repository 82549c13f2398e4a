"""What every CAV is handed after a decision period, in one numba call: :func:`agent_view`.

From the instant's :class:`~safe_rmm.env.perception.Percept` and the world it builds the ego
features and the observation (:mod:`safe_rmm.env.observation`), the planner's action masks
(:func:`~safe_rmm.control.planner_kernels.action_masks`) and the perception errors on the others
(``infos[agent]["perception_error"]``); :func:`view_constants` gathers the arguments that stay
the same all episode. :func:`lane_block` and :func:`conflict_features` add the optional feature
blocks, and :func:`critic_state` is the true global state of a centralised critic.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from safe_rmm.control.planner_kernels import action_masks
from safe_rmm.env.base_features import ego_features, observe_kernel
from safe_rmm.env.conflicts import conflict_block
from safe_rmm.env.lane_features import lane_features
from safe_rmm.env.observation import N_EGO, PER_OTHER, ObservationConfig, lat_scale
from safe_rmm.env.perception import Percept

STATE_PER_VEHICLE = 9  # critic_state's features per vehicle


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
    :func:`~safe_rmm.env.base_features.observe` and
    :func:`~safe_rmm.control.planner_kernels.action_masks`.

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


def lane_block(cfg: ObservationConfig, world, lanes, percept: Percept) -> np.ndarray:
    """:func:`~safe_rmm.env.lane_features.lane_features` of every CAV (n_cav, 9) from the lane
    reports of ``percept``; ``lanes`` is the road's :class:`~safe_rmm.control.lanes.LaneTable`."""
    on_lane = _reported(percept)
    idx = world.cav_idx
    own = world.lane[idx]
    ids = np.stack([own, lanes.left[own], lanes.right[own]], axis=1)
    psi = world.state[idx, 2]
    return lane_features(
        cfg,
        percept.truth[idx],
        idx,
        np.stack([np.cos(psi), np.sin(psi)], axis=1),
        percept.perceived,
        on_lane,
        ids.astype(np.int64),
    )


def conflict_features(cfg, world, slots: np.ndarray, percept: Percept, intent) -> np.ndarray:
    """:func:`~safe_rmm.env.conflicts.conflict_block` of every CAV from the lane reports of
    ``percept`` and the observed ``slots`` (n_cav, k); ``cfg`` is the run configuration (its
    barrier's body and clearance, the planner's intent levels), ``intent`` (n_cav,) the CAVs'
    levels."""
    bc = cfg.barrier
    clear = bc.zone_clear
    return conflict_block(
        world,
        slots,
        percept.perceived,
        _reported(percept),
        intent,
        cfg.planner.intent_levels,
        cfg.observation.pos_scale,
        clear,
        bc.cross_range,
    )


def _reported(percept: Percept) -> np.ndarray:
    """(n, n_lanes) bool: the lanes every vehicle is reported on."""
    if percept.reports is None:
        raise ValueError("the lane and conflict features need the lane reports (Perception)")
    return percept.reports > 0.0


def critic_state(world, truth, is_hdv, progress, vel_scale: float, time_frac: float) -> np.ndarray:
    """Global state for a centralised critic, (n * 9 + 1,) float32, true values: per vehicle
    x, y / 100 m, vx, vy / ``vel_scale``, cos, sin psi, is_hdv (n,), crashed, route progress
    (CAVs, ``progress`` (n_cav,); 0 for HDVs); then ``time_frac``, the elapsed share of the
    episode. ``truth`` (n, 4) is (x, y, vx, vy)."""
    vs, ps = vel_scale, 100.0
    st, out = world.state, np.empty(world.n * STATE_PER_VEHICLE + 1, dtype=np.float32)
    per = out[:-1].reshape(world.n, STATE_PER_VEHICLE)
    per[:, 0], per[:, 1] = st[:, 0] / ps, st[:, 1] / ps
    per[:, 2], per[:, 3] = truth[:, 2] / vs, truth[:, 3] / vs
    per[:, 4], per[:, 5] = np.cos(st[:, 2]), np.sin(st[:, 2])
    per[:, 6], per[:, 7], per[:, 8] = is_hdv, world.crashed, 0.0
    per[world.cav_idx, 8] = progress
    out[-1] = time_frac
    return out
