"""The rule-based planner's parameters (RULE, :mod:`~safe_rmm.baselines.rule`): safe sequencing,
car following and MOBIL; lengths in m, speeds in m/s, accelerations in m/s^2, times in s."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from safe_rmm.config import Frozen
from safe_rmm.robustness import PERCEPTION_BOUND


class RuleConfig(Frozen):
    """Parameters of the rule-based planner (lengths in m, speeds in m/s, times in s)."""

    phi_s: float = Field(1.2, ge=0, description="time headway of the safe sequencing [s]")
    delta_s: float = Field(6.74, ge=0, description="standstill part of the headway [m]")
    epsilon: float = Field(
        PERCEPTION_BOUND,
        ge=0,
        description="worst-case shift of perceived positions [m]; in a run config: "
        "max of robustness.epsilon's x, y",
    )
    epsilon_speed: float = Field(
        PERCEPTION_BOUND,
        ge=0,
        description="worst-case shift of speeds [m/s]; in a run config: "
        "max of robustness.epsilon's vx, vy",
    )
    clearance: float = Field(
        1.0,
        ge=0,
        description="a body occupies a point within (length + width) / 2 + clearance of it [m]",
    )
    v_floor: float = Field(
        1.0,
        gt=0,
        description="slowest speed assumed for a vehicle that "
        "must clear a point before the ego [m/s]",
    )
    nominal_fallback: bool = Field(
        True,
        description="no worst-case safe action: take the "
        "fastest one free of overlap at the perceived states",
    )
    lookahead: float = Field(80.0, gt=0, description="conflict points farther ahead ignored [m]")
    horizon: float = Field(10.0, gt=0, description="horizon of the ego's predicted profile [s]")
    dt: float = Field(0.1, gt=0, description="step of the predicted profile [s]")
    speed_gain: float = Field(1.5, gt=0, description="ego model a = min(a_ref, gain (v_ref - v))")
    cav_priority: bool = Field(True, description="lower world index goes first between CAVs")
    cav_order: Literal["auto", "index", "first_come"] = Field(
        "auto",
        description="priority between CAVs: by world index, or first come (V2V "
        "arrival times); auto: first_come on intersection_dense, index elsewhere",
    )
    idm_b: float = Field(3.0, gt=0, description="car-following IDM comfortable braking [m/s^2]")
    idm_s0: float = Field(2.0, ge=0, description="car-following IDM jam distance [m]")
    politeness: float = Field(0.3, ge=0, description="MOBIL politeness p")
    threshold: float = Field(2.0, description="MOBIL incentive threshold [m/s^2]")
    b_safe: float = Field(0.0, ge=0, description="MOBIL: new follower's a~_n >= -b_safe [m/s^2]")
    follow_headway: float = Field(1.4, gt=0, description="kinematic estimate: v = gap / T [s]")
    relax_time: float = Field(0.5, gt=0, description="kinematic estimate: a = dv / tau [s]")
    follow_range: float = Field(60.0, gt=0, description="leaders / followers within this [m]")
