"""The planner z(x, a): high-level action -> reference path and acceleration (paper Sec. IV-B).

A lane change re-targets the CAV's lane at once and makes the reference path blend smoothly
(smoothstep in the lateral offset) from where the vehicle is to the centre of the new lane over
``max(lc_min_length, v * lc_duration)`` metres. It completes when the vehicle is within
``lc_done_offset`` of the new centre line, or times out after ``lc_timeout`` seconds. While one
runs, further lane changes are masked; the throttle actions still set the reference acceleration.
"""

from __future__ import annotations

import numpy as np
from pydantic import Field

from safe_rmm.config import Frozen
from safe_rmm.control.actions import (
    CHANGE_LANE_LEFT,
    CHANGE_LANE_RIGHT,
    n_actions,
    reference_accel,
)
from safe_rmm.control.base import Reference


class PlannerConfig(Frozen):
    """Reference generation parameters."""

    throttle_levels: int = Field(5, ge=1, le=10, description="k lane-keeping throttle levels")
    lc_duration: float = Field(3.0, gt=0, description="lane-change length in time at speed [s]")
    lc_min_length: float = Field(15.0, gt=0, description="minimum lane-change length [m]")
    lc_timeout: float = Field(4.0, gt=0, description="lane change gives up after this [s]")
    lc_done_offset: float = Field(0.3, gt=0, description="|d| that completes a change [m]")
    lat_accel_max: float = Field(3.0, gt=0, description="curve speed cap sqrt(a_lat / kappa)")


def curve_speed(lane, s: float, horizon: float, a_lat: float) -> float:
    """Highest speed [m/s] whose lateral acceleration stays below ``a_lat`` over ``horizon`` m."""
    k = lane.max_curvature(s - 2.0, s + horizon)
    return float(np.sqrt(a_lat / k)) if k > 1e-6 else float("inf")



class Planner:
    """Per-episode planner state for ``n`` CAVs (lane changes in progress)."""

    def __init__(self, cfg: PlannerConfig, a_max: float, n: int) -> None:
        self.cfg, self.a_max = cfg, a_max
        self.n_actions = n_actions(cfg.throttle_levels)
        self.action = np.zeros(n, dtype=np.int64)
        self.changing = np.zeros(n, dtype=bool)
        self.lc_t0 = np.zeros(n)
        self.lc_d0 = np.zeros(n)
        self.lc_s0 = np.zeros(n)
        self.lc_len = np.ones(n)

    def mask(self, world, k: int) -> np.ndarray:
        """(n_actions,) int8 availability of each action for CAV ``k``."""
        i = world.cav_idx[k]
        lane = world.road.lanes[world.lane[i]]
        m = np.ones(self.n_actions, dtype=np.int8)
        in_zone = lane.change_range[0] <= world.s[i] <= lane.change_range[1]
        free = in_zone and not self.changing[k] and not world.crashed[i]
        m[CHANGE_LANE_LEFT] = free and lane.left >= 0
        m[CHANGE_LANE_RIGHT] = free and lane.right >= 0
        return m

    def set_action(self, world, k: int, action: int) -> None:
        """Apply CAV ``k``'s new action (a masked lane change is treated as keep-lane)."""
        self.action[k] = action
        if action not in (CHANGE_LANE_LEFT, CHANGE_LANE_RIGHT) or not self.mask(world, k)[action]:
            return
        i = world.cav_idx[k]
        lane = world.road.lanes[world.lane[i]]
        world.set_lane(i, lane.left if action == CHANGE_LANE_LEFT else lane.right)
        self.changing[k] = True
        self.lc_t0[k] = world.time
        self.lc_d0[k] = world.d[i]
        self.lc_s0[k] = world.s[i]
        self.lc_len[k] = max(self.cfg.lc_min_length, world.state[i, 3] * self.cfg.lc_duration)

    def update(self, world) -> None:
        """Finish lane changes that reached the new centre line or timed out."""
        for k in np.nonzero(self.changing)[0]:
            i = world.cav_idx[k]
            near = abs(world.d[i]) < self.cfg.lc_done_offset
            done = near and world.s[i] > self.lc_s0[k] + 0.5 * self.lc_len[k]
            if done or world.time - self.lc_t0[k] >= self.cfg.lc_timeout:
                self.changing[k] = False

    def reference(self, world, k: int) -> Reference:
        """z(x_k, a_k): the reference of CAV ``k`` under its current action."""
        i = world.cav_idx[k]
        lane = world.road.lanes[world.lane[i]]
        a_ref = reference_accel(int(self.action[k]), self.cfg.throttle_levels, self.a_max)
        v_ref = min(lane.speed_limit,
                    curve_speed(lane, world.s[i], 25.0, self.cfg.lat_accel_max))
        if self.changing[k]:
            return Reference(int(world.lane[i]), a_ref, v_ref, float(self.lc_d0[k]),
                             float(self.lc_s0[k]), float(self.lc_len[k]))
        return Reference(int(world.lane[i]), a_ref, v_ref)
