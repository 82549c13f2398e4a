"""The planner z(x, a): high-level action -> reference path and acceleration (paper Sec. IV-B).

The planner keeps each CAV's *target lane* (``target_lane``, HighwayEnv's ``target_lane_index``)
in its own state and never writes the world: the closed loop (:mod:`safe_rmm.control.closed_loop`)
makes the vehicles follow the target lanes (``World.lane`` is the lane each vehicle drives in,
its Frenet frame and lane corridor).

A lane change re-targets the CAV's lane at once and makes the reference path blend smoothly
(smoothstep in the lateral offset) from where the vehicle is to the centre of the new lane over
``max(lc_min_length, v * lc_duration)`` metres. It completes when the vehicle is within
``lc_done_offset`` of the new centre line, or times out after ``lc_timeout`` seconds. A change
that times out before the vehicle has even left its old lane (it is still within
``lc_start_offset`` of the old centre line, because the controller held the change for want of
a safe gap) is *aborted*: the CAV's target goes back to its old lane, so that it neither keeps
steering for a lane it cannot enter nor stays reported on it. A change that timed out under way
completes. While one runs, further lane changes are masked; the throttle actions still set the
reference acceleration.

Under ``action_set = "coordinated"`` an action also carries an intent level for the CAV-CAV
crossing order (:mod:`safe_rmm.control.order`); the planner keeps each CAV's level (``intent``)
and the controller reads it from the :class:`~safe_rmm.control.base.Scene`. A refused *go*
(:meth:`Planner.refuse`) is held at the yield level until the CAV's next decision.

The planner state is a struct of arrays over the CAVs; the per-tick work (speed caps, offsets,
lane-change completion, action masks) is done for all CAVs at once by the numba kernels of
:mod:`safe_rmm.control.planner_kernels`, which the fused closed loop
(:mod:`safe_rmm.control.fused`) calls too.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field

from safe_rmm.config import Frozen
from safe_rmm.control.actions import (
    CHANGE_LANE_LEFT,
    CHANGE_LANE_RIGHT,
    n_actions,
    n_coordinated,
    reference_accel,
    split,
)
from safe_rmm.control.base import Reference
from safe_rmm.control.lanes import LaneTable, lane_table
from safe_rmm.control.planner_kernels import action_masks, finish_lane_changes, plan


class PlannerConfig(Frozen):
    """Reference generation parameters."""

    throttle_levels: int = Field(5, ge=1, le=10, description="k lane-keeping throttle levels")
    lc_duration: float = Field(3.0, gt=0, description="lane-change length in time at speed [s]")
    lc_min_length: float = Field(15.0, gt=0, description="minimum lane-change length [m]")
    lc_timeout: float = Field(4.0, gt=0, description="lane change gives up after this [s]")
    lc_done_offset: float = Field(0.3, gt=0, description="|d| that completes a change [m]")
    lc_start_offset: float = Field(0.5, gt=0, description="|d| below which a change may start")
    lat_accel_max: float = Field(3.0, gt=0, description="curve speed cap sqrt(a_lat / kappa)")
    action_set: Literal["paper", "coordinated"] = Field(
        "paper",
        description="paper: the 8 actions of Table I; coordinated: each also carries "
        "a right-of-way intent level for the CAV-CAV crossing order (control.order)",
    )
    intent_levels: int = Field(
        2, ge=2, le=8, description="intent levels of the coordinated set (0 go .. L-1 yield)"
    )

    @property
    def coordinated(self) -> bool:
        return self.action_set == "coordinated"

    @property
    def n_base(self) -> int:
        """The paper's action count for ``throttle_levels``."""
        return n_actions(self.throttle_levels)

    @property
    def n_actions(self) -> int:
        """Size of the action space of this action set."""
        if self.coordinated:
            return n_coordinated(self.throttle_levels, self.intent_levels)
        return self.n_base


class Planner:
    """Per-episode planner state for ``n`` CAVs (index ``k``, world index ``world.cav_idx[k]``).

    Attributes:
        target_lane: (n,) int64 the lane each CAV's reference path follows (a lane change
            re-targets it at once; an aborted one gives it back).
        action: (n,) current action of each CAV; a_ref: (n,) its reference acceleration [m/s^2].
        changing: (n,) lane change in progress; lc_t0 [s], lc_d0 [m], lc_s0 [m], lc_len [m]:
            (n,) start time, initial offset, start arc length and length of the last change;
            lc_from: (n,) the lane it started from (-1: none yet).
        intent: (n,) int64 intent level of each CAV (always 0 under ``paper``); refused: (n,)
            its last *go* was refused this decision period.
    """

    def __init__(self, cfg: PlannerConfig, a_max: float, lanes: np.ndarray) -> None:
        """``lanes`` (n,): the lanes the CAVs start on (their first targets)."""
        n = len(lanes)
        self.cfg, self.a_max = cfg, a_max
        self.target_lane = np.array(lanes, dtype=np.int64)
        self.n_base = cfg.n_base
        self.n_actions = cfg.n_actions
        self.intent = np.zeros(n, dtype=np.int64)
        self.refused = np.zeros(n, dtype=bool)
        self.action = np.zeros(n, dtype=np.int64)
        self.a_ref = np.full(n, reference_accel(0, cfg.throttle_levels, a_max))
        self.changing = np.zeros(n, dtype=bool)
        self.lc_t0 = np.zeros(n)
        self.lc_d0 = np.zeros(n)
        self.lc_s0 = np.zeros(n)
        self.lc_len = np.ones(n)
        self.lc_from = np.full(n, -1, dtype=np.int64)
        self._a_ref_of = [
            reference_accel(a, cfg.throttle_levels, a_max) for a in range(self.n_base)
        ]
        self._table: LaneTable | None = None

    def table(self, world) -> LaneTable:
        """The packed lane facts of ``world.road`` (one road per episode)."""
        if self._table is None:
            self._table = lane_table(world.road)
        return self._table

    def masks(self, world) -> np.ndarray:
        """(n, n_base) int8 availability of each base action for every CAV (a fresh array);
        :meth:`tile` spreads it over the intent levels."""
        t = self.table(world)
        out = np.empty((len(self.action), self.n_base), dtype=np.int8)
        action_masks(
            out,
            world.cav_idx,
            world.lane,
            world.s,
            world.d,
            self.changing,
            world.crashed,
            t.left,
            t.right,
            t.change_lo,
            t.change_hi,
            self.cfg.lc_start_offset,
        )
        return out

    def mask(self, world, k: int) -> np.ndarray:
        """(n_base,) int8 availability of each base action for CAV ``k``."""
        return self.masks(world)[k].copy()

    def tile(self, masks: np.ndarray) -> np.ndarray:
        """Base-action masks (..., n_base) -> (..., n_actions): the same at every level."""
        if self.n_actions == self.n_base:
            return masks
        return np.tile(masks, (1,) * (masks.ndim - 1) + (self.n_actions // self.n_base,))

    def decide(self, world, actions) -> np.ndarray:
        """Apply each CAV's new action (``actions`` (n,) ints, one per CAV); returns (n,) bool:
        where a lane change started (its target lane is set; :meth:`start_changes` completes
        it once the vehicles follow their targets)."""
        masks = self.masks(world)
        return np.array(
            [self.set_action(world, k, a, masks[k]) for k, a in enumerate(actions)], dtype=bool
        )

    def set_action(self, world, k: int, action: int, mask: np.ndarray) -> bool:
        """Apply CAV ``k``'s new action, given its base-action ``mask`` (a masked lane change is
        treated as keep-lane); under ``coordinated`` also its intent level (which lifts a
        refusal). Returns whether a lane change started."""
        if self.cfg.coordinated:
            if action >= self.n_actions:
                raise ValueError(f"action {action} outside 0..{self.n_actions - 1}")
            action, self.intent[k] = split(int(action), self.n_base)
            self.refused[k] = False
        if 0 <= action < self.n_base:
            self.a_ref[k] = self._a_ref_of[action]
        else:  # raises for an unknown action (negative ones count as KEEP_LANE_MAX)
            self.a_ref[k] = reference_accel(int(action), self.cfg.throttle_levels, self.a_max)
        self.action[k] = action
        if action not in (CHANGE_LANE_LEFT, CHANGE_LANE_RIGHT) or not mask[action]:
            return False
        t, lane = self.table(world), self.target_lane[k]
        self.lc_from[k] = lane
        self.target_lane[k] = t.left[lane] if action == CHANGE_LANE_LEFT else t.right[lane]
        self.changing[k] = True
        return True

    def start_changes(self, world, started: np.ndarray) -> None:
        """Where a change ``started`` (n,) bool, record its path from where the vehicle is now
        on its target lane (``world`` already follows the targets): start time, offset, arc
        length and length."""
        for k in np.flatnonzero(started):
            i = world.cav_idx[k]
            self.lc_t0[k] = world.time
            self.lc_d0[k] = world.d[i]
            self.lc_s0[k] = world.s[i]
            self.lc_len[k] = max(self.cfg.lc_min_length, world.state[i, 3] * self.cfg.lc_duration)

    def refuse(self, k: int) -> None:
        """CAV ``k``'s *go* was refused: it yields (top level) until its next decision."""
        self.intent[k] = self.cfg.intent_levels - 1
        self.refused[k] = True

    def update(self, world) -> bool:
        """Finish lane changes that reached the new centre line or timed out (aborting those
        that timed out short of the new lane); returns whether a target lane was given back."""
        return finish_lane_changes(
            self.changing,
            self.lc_t0,
            self.lc_s0,
            self.lc_len,
            self.lc_from,
            world.cav_idx,
            self.target_lane,
            world.s,
            world.d,
            world.time,
            self.cfg.lc_done_offset,
            self.cfg.lc_timeout,
            world.lane_width - self.cfg.lc_start_offset,
        )

    def reference(self, world, k: int) -> Reference:
        """z(x_k, a_k): the reference of CAV ``k`` under its current action."""
        t = self.table(world)
        v_ref, d0, s0, length = plan(
            k,
            world.cav_idx[k],
            self.target_lane,
            world.s,
            self.changing,
            self.lc_d0,
            self.lc_s0,
            self.lc_len,
            self.cfg.lat_accel_max,
            t.speed_limit,
            t.kappa_s,
            t.kappa,
            t.kappa_off,
        )
        lane = int(self.target_lane[k])
        if self.changing[k]:
            return Reference(lane, float(self.a_ref[k]), v_ref, d0, s0, length)
        return Reference(lane, float(self.a_ref[k]), v_ref)

    def references(self, world) -> list[Reference]:
        """z(x, a) of every CAV, index-aligned with ``world.cav_idx``."""
        return [self.reference(world, k) for k in range(len(self.action))]
