"""The barrier's configuration: the neighbour cases, the ellipse of each and why it covers the
bodies, and the robustness and selection settings (:class:`BarrierConfig`).

The barrier itself, its derivatives and robust forms are :mod:`safe_rmm.control.barrier`; the
frame, ``a``, ``b``, ``v0`` and the cases are defined in its module doc.

Why ``b >= 0`` implies disjoint true rectangles (half sizes ``l = length/2``, ``w = width/2``):
if the ego's heading is within ``ego_heading_max`` of ``theta`` and the other's within
``other_heading_max``, each body lies inside its axis-aligned box in the frame, of half extents
``hx(alpha) = max_{|a|<=alpha} l|cos a| + w|sin a|`` and ``hy(alpha) = max l|sin a| + w|cos a|``.
Overlapping bodies have overlapping boxes, so ``|r_long| <= X = hx_i + hx_j`` and
``|r_lat| <= Y = hy_i + hy_j``. :meth:`CaseParams.coverage` checks that the smallest ellipse
(``v = 0``: semi-axes ``a v0``, ``b v0``) strictly contains the box ``[-X, X] x [-Y, Y]``
(``X^2/(a v0)^2 + Y^2/(b v0)^2 < 1``); larger speeds only enlarge the ellipse, so ``b >= 0``
excludes overlap at every speed. Defaults: the ego within 0.4 rad of its lane, which the MPC
enforces on its plan (``MpcConfig.heading_bound``, with a margin for the truth model's lag);
same lane (i) and crossing (iii) allow any heading of the other vehicle (turning lanes, crossing
traffic); the target lane of a lane change (ii) assumes the other within 0.4 rad of the lane
(CAVs are held to it by their own MPC; HDVs keep their lanes or change gently). A validator
rejects parameters that break this.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field, field_validator, model_validator

from safe_rmm.config import Frozen
from safe_rmm.robustness import PERCEPTION_BOUND
from safe_rmm.sim.dynamics import BODY_LENGTH, BODY_WIDTH

PRECEDING, LANE_FRONT, LANE_REAR, CROSSING = 0, 1, 2, 3
CASE_NAMES = ("preceding", "lane_change_front", "lane_change_rear", "crossing")
VERTEX, LIPSCHITZ, STOP = 0, 1, 2


def _half_extents(alpha: float, half_l: float, half_w: float) -> tuple[float, float]:
    """Largest frame half extents (long, lat) of a body whose heading is within ``alpha``."""
    diag = float(np.hypot(half_l, half_w))
    hx = (
        diag
        if alpha >= np.arctan2(half_w, half_l)
        else (half_l * np.cos(alpha) + half_w * np.sin(alpha))
    )
    hy = (
        diag
        if alpha >= np.arctan2(half_l, half_w)
        else (half_l * np.sin(alpha) + half_w * np.cos(alpha))
    )
    return float(hx), float(hy)


class CaseParams(Frozen):
    """Ellipse weights of one neighbour case; semi-axes ``a (v + v0)``, ``b (v + v0)`` [m]."""

    a: float = Field(gt=0, description="longitudinal weight [s] (time headway)")
    b: float = Field(gt=0, description="lateral weight [s]")
    v0: float = Field(gt=0, description="speed offset [m/s]; a*v0, b*v0 = standstill axes [m]")
    ego_heading_max: float = Field(
        0.4,
        ge=0,
        le=np.pi / 2,
        description="assumed |ego heading - lane heading| [rad] "
        "(the MPC bounds its plan below this, MpcConfig.heading_*)",
    )
    other_heading_max: float = Field(
        np.pi / 2, ge=0, le=np.pi / 2, description="assumed |other heading - lane heading| [rad]"
    )

    def coverage(self, length: float = BODY_LENGTH, width: float = BODY_WIDTH) -> float:
        """``X^2/(a v0)^2 + Y^2/(b v0)^2``: < 1 iff b >= 0 excludes overlap (module doc)."""
        hxi, hyi = _half_extents(self.ego_heading_max, length / 2, width / 2)
        hxj, hyj = _half_extents(self.other_heading_max, length / 2, width / 2)
        return ((hxi + hxj) / (self.a * self.v0)) ** 2 + ((hyi + hyj) / (self.b * self.v0)) ** 2


# Fields added after runs were saved: a run's identity (eval.training) leaves each out while it
# has its default, so that the runs saved before it existed keep theirs (their policies play
# under the controller as it is now; evaluation cells are keyed on it and so redone).
LATER_FIELDS = (
    "cross_chain_stop",
    "diverge_follow",
    "box_corners",
    "cross_chain_hurry",
    "merge_commit",
    "clear_exit",
    "clear_bits",
    "clear_follow",
    "commit_spare",
)


class BarrierConfig(Frozen):
    """Barrier shapes, robustness and neighbour selection of the MPC-CBF controllers."""

    preceding: CaseParams = Field(
        CaseParams(a=1.0, b=1.2, v0=6.0),
        description="case i: nearest ahead in the ego lane corridor",
    )
    lane_change: CaseParams = Field(
        CaseParams(a=1.0, b=0.4, v0=10.0, other_heading_max=0.4),
        description="case ii: front and rear in the target lane",
    )
    crossing: CaseParams = Field(
        CaseParams(a=1.4, b=1.2, v0=5.0), description="case iii: crossing / merging lanes"
    )
    epsilon: tuple[float, float, float, float] = Field(
        (PERCEPTION_BOUND,) * 4,
        description="robust bound on the perception error of (x, y [m], vx, vy [m/s]); in a "
        "run config: robustness.epsilon (safe_rmm.robustness)",
    )
    robust: Literal["vertex", "lipschitz"] = Field("vertex", description="worst-case form")
    gamma: float = Field(0.25, gt=0, le=1, description="DT-CBF rate: b+ >= (1 - gamma) b")
    max_neighbours: int = Field(3, ge=1, le=8, description="constrained vehicles per CAV")
    ahead_range: float = Field(60.0, gt=0, description="case i/ii front look-ahead [m]")
    rear_range: float = Field(30.0, gt=0, description="case ii rear look-back [m]")
    cross_range: float = Field(80.0, gt=0, description="case iii: distance to a conflict [m]")
    clearance: float = Field(1.0, ge=0, description="past a conflict point by (L+W)/2 + this [m]")
    commit_margin: float = Field(1.0, ge=0, description="extra stopping distance [m]")
    cav_priority: bool = Field(True, description="crossing CAVs: lower index goes first")
    lane_reports: Literal["none", "cav", "all"] = Field(
        "all",
        description="whose lane reports narrow the lateral error box: nobody, CAVs "
        "(V2V), or CAVs and map-matched HDVs (V2V + V2I); see env.perception.lane_reports",
    )
    merge_yield: bool = Field(True, description="case iii merges: go first only with a safe gap")
    cross_yield: bool = Field(
        True,
        description="case iii crossings with an HDV: stop before the zone (its geometric "
        "start) unless the ego can clear it first (commitment.cross_ahead_ok)",
    )
    cross_chain: bool = Field(
        True,
        description="case iii with HDVs: conflict zones that overlap on the ego lane (no "
        "standing room between them) are one decision (crossings.chain_blocks): the ego "
        "goes ahead of all their HDVs or stops before the first",
    )
    cross_chain_stop: bool = Field(
        True,
        description="with cross_chain: zones closer than the ego's stopping distance at its "
        "speed are one block too (no room to stop between them after clearing the first)",
    )
    cross_chain_hurry: bool = Field(
        True,
        description="with cross_chain_stop: the room to stop between two zones is the "
        "stopping distance at the speed the ego leaves the first with when it hurries "
        "through it (not at its speed now)",
    )
    clear_exit: bool = Field(
        True,
        description="the ego clears a conflict zone ahead of another vehicle only if the "
        "vehicles ahead of it (case i, the front of case ii) cannot stop it inside the zone: "
        "the worst-case stopping point of each, less the ego's length and stop_margin, lies "
        "past the zone's end (crossings._exit_room)",
    )
    clear_follow: bool = Field(
        True,
        description="the ego clears a conflict zone ahead of another vehicle only if it can "
        "hurry out of it without entering the ellipse of a vehicle ahead (case i, the front "
        "of case ii) that brakes at the hardest from the slowest speed of its box: a "
        "barrier that holds it back would leave it in the zone (crossings._hurry_free)",
    )
    commit_spare: float = Field(
        0.2,
        ge=0,
        description="[s] an ego that can still stop before a crossing (or a block of them) "
        "goes on towards it, to clear the zone ahead of an HDV, only with this much time to "
        "spare over commitment.cross_ahead_ok's worst case; once committed it needs none. "
        "Its hurry lags the model (actuator lag, the ticks before it commits): a go with no "
        "time to spare turns into a kept constraint inside the zone (crossings.mark_crossings)",
    )
    clear_bits: bool = Field(
        True,
        description="each CAV tells the others (V2V, one bit per lane) whether it is outside "
        "the stretch of its lane that runs near theirs, and their bands of its lane report "
        "leave that stretch out: a CAV waiting short of a crossing is not taken for one "
        "standing in the path (control.clear_bits)",
    )
    merge_commit: bool = Field(
        True,
        description="a vehicle is committed to a merge once it cannot stop before the merge's "
        "wait point (where the lanes are apart), not s_e - zone_clear: bodies on converging "
        "lanes touch before that (commitment.committed_lanes)",
    )
    box_corners: bool = Field(
        True,
        description="the perceived error box projected on a lane reaches its corners' "
        "projections (select_kernels.corner_spans): on a curve the linear extent misses them",
    )
    diverge_follow: bool = Field(
        True,
        description="case i: a vehicle ahead on a lane that leaves the ego lane's approach "
        "with it (a diverge) is followed until its lane is merges.MERGE_APART from the "
        "ego's (control.diverges)",
    )
    merge_accel: float = Field(
        2.0, gt=0, description="ego acceleration assumed after a merge [m/s^2]"
    )
    merge_lat_accel: float = Field(
        3.0,
        gt=0,
        description="curve speed cap assumed for the "
        "ego up to the merge, sqrt(a_lat / kappa) [m/s^2]",
    )
    merge_horizon: float = Field(
        4.0,
        gt=0,
        description="gap checked until this long after the ego clears the merge point [s]",
    )
    merge_headway: float = Field(
        0.3,
        ge=0,
        description="time headway of the follower on top of the contact length and clearance [s]",
    )
    stopping: bool = Field(
        True,
        description="also keep a braking-safe distance to vehicles "
        "ahead on the ego's way (stopping-distance barrier, control.barrier's module doc)",
    )
    stop_decel: float = Field(
        5.0,
        gt=0,
        description="ego braking beta the stopping barrier "
        "assumes [m/s^2] (used as min(beta, |a_min|))",
    )
    stop_lag: float = Field(
        0.3,
        ge=0,
        description="ego delay tau before braking at beta: actuator lag and jerk limit [s]",
    )
    stop_margin: float = Field(
        1.0, ge=0, description="distance kept at standstill beyond the body length [m]"
    )
    no_reverse: bool = Field(True, description="same-direction vehicles never move backward")
    recovery: bool = Field(True, description="if b < 0 already, require b not to decrease")
    length: float = Field(
        BODY_LENGTH, gt=0, description="body length the coverage is checked for [m]"
    )
    width: float = Field(BODY_WIDTH, gt=0, description="body width the coverage is checked for [m]")

    @field_validator("epsilon", mode="before")
    @classmethod
    def _scalar_eps(cls, v):
        return (float(v),) * 4 if isinstance(v, int | float) else v

    @model_validator(mode="after")
    def _check(self) -> BarrierConfig:
        if any(e < 0 for e in self.epsilon):
            raise ValueError("epsilon must be non-negative")
        for name in ("preceding", "lane_change", "crossing"):
            c = getattr(self, name).coverage(self.length, self.width)
            if c >= 1.0:
                raise ValueError(
                    f"{name}: ellipse at v=0 does not cover the bodies "
                    f"(X^2/(a v0)^2 + Y^2/(b v0)^2 = {c:.3f} >= 1)"
                )
        return self

    def case(self, kind: int) -> CaseParams:
        return (self.preceding, self.lane_change, self.lane_change, self.crossing)[kind]

    @property
    def mode(self) -> int:
        return VERTEX if self.robust == "vertex" else LIPSCHITZ

    @property
    def zone_clear(self) -> float:
        """How far before and past a conflict point a body still occupies it [m]: half its
        length and width plus ``clearance`` (``clr`` of :mod:`~safe_rmm.control.crossings`)."""
        return 0.5 * (self.length + self.width) + self.clearance

    @property
    def ego_heading_max(self) -> float:
        """The ego heading error [rad] every case's coverage assumes (the smallest)."""
        return min(c.ego_heading_max for c in (self.preceding, self.lane_change, self.crossing))
