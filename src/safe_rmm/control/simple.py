"""A simple lane-keeping, speed-tracking controller (no safety constraints).

It follows the reference path by pure pursuit and tracks the reference acceleration, capped by
a proportional pull toward the reference speed. It ignores every other vehicle: with
``KEEP_LANE_MAX`` it is the "full throttle, ignore others" policy used to check that scenarios
really contain conflicts.
"""

from __future__ import annotations

import numpy as np
from pydantic import Field

from safe_rmm.config import Frozen
from safe_rmm.control.base import Controller, ControlResult, Scene
from safe_rmm.sim.tracking import pursuit_steer


class SimpleConfig(Frozen):
    speed_gain: float = Field(1.5, gt=0, description="pull toward v_ref [1/s]")


class LaneKeepingController(Controller):
    """Pure pursuit + capped reference acceleration."""

    name = "simple"

    def __init__(self, cfg: SimpleConfig | None = None) -> None:
        self.cfg = cfg or SimpleConfig()

    def control(self, scene: Scene) -> list[ControlResult]:
        road, vc = scene.road, scene.vehicle
        out = []
        for k, ref in enumerate(scene.refs):
            x, y, psi, v = scene.ego[k, :4]
            a = min(ref.a_ref, self.cfg.speed_gain * (ref.v_ref - v))
            a = float(np.clip(a, vc.a_min, vc.a_max))
            s = scene.ego_s[k]
            phi = pursuit_steer(x, y, psi, v, ref.lane, s, float(ref.d_ref(s + max(6.0, 0.9 * v))),
                                road.pts, road.cum, road.offsets, vc.wheelbase, vc.steer_max)
            out.append(ControlResult(np.array([a, phi])))
        return out
