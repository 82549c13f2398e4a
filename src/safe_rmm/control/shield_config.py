"""The CBF shield's parameters (:mod:`~safe_rmm.control.shield`): the barriers' safe distance
and class-K gain, the QP's weights and slacks, and the robust variant's perception error bound
(SI units)."""

from __future__ import annotations

from pydantic import Field

from safe_rmm.config import Frozen
from safe_rmm.robustness import PERCEPTION_BOUND


class ShieldConfig(Frozen):
    """Barrier, robustness and QP parameters (SI units)."""

    tau: float = Field(0.4, ge=0, description="time headway in the safe distance [s]")
    kappa: float = Field(1.0, ge=0, description="weight of the braking distances (MCP 0.4)")
    d0: float = Field(4.0, ge=0, description="standstill bumper gap [m]")
    d0_conflict: float = Field(2.0, ge=0, description="standstill gap at conflict points [m]")
    eta: float = Field(0.95, gt=0, description="class-K gain of dh/dt + eta h >= 0 [1/s]")
    t_s: float = Field(0.05, ge=0, description="steering look-ahead in k_phi [s]")
    steer_band: float = Field(0.02, ge=0, description="max |phi - phi_cmd| the QP may use [rad]")
    slack_max: float = Field(1.0, ge=0, description="bound of a hard barrier's slack [m/s]")
    slack_weight: float = Field(100.0, gt=0, description="rho of hard slacks (MCP: 1e4 zeta)")
    soft_weight: float = Field(1.0, gt=0, description="rho of soft (own-lane rear) slacks")
    w_accel: float = Field(1.0, gt=0, description="weight of (a - a_cmd)^2 [s^4/m^2]")
    w_steer: float = Field(10.0, gt=0, description="weight of (phi - phi_cmd)^2 [1/rad^2]")
    lead_accel: float = Field(0.0, le=0, description="front vehicle's assumed a [m/s^2]")
    robust: bool = Field(False, description="worst case over the perception error box")
    error_bound: float | None = Field(
        None,
        ge=0,
        description="eps [m, m/s]; None: safe_rmm.robustness.PERCEPTION_BOUND; in a run "
        "config: max(robustness.epsilon)",
    )
    horizon: float = Field(80.0, gt=0, description="neighbour search distance [m]")
    conflict_clear: float = Field(1.0, ge=0, description="extra clearance at conflicts [m]")
    corridor_margin: float = Field(0.0, ge=0, description="widening of lane membership [m]")
    lc_decel: float = Field(2.0, ge=0, description="braking a lane change may need [m/s^2]")
    max_rows: int = Field(10, ge=2, le=40, description="barrier rows in the QP")

    @property
    def eps(self) -> float:
        """Effective perception error bound [m, m/s] (0 for the non-robust shield)."""
        bound = PERCEPTION_BOUND if self.error_bound is None else self.error_bound
        return bound if self.robust else 0.0
