"""A simple lane-keeping, speed-tracking controller (no safety constraints).

It follows the reference path by pure pursuit and tracks the reference acceleration, capped by
a proportional pull toward the reference speed. It ignores every other vehicle: with
``KEEP_LANE_MAX`` it is the "full throttle, ignore others" policy used to check that scenarios
really contain conflicts.

The law is one numba function, :func:`lane_keeping`. :meth:`LaneKeepingController.control` runs
it for every CAV of a :class:`~safe_rmm.control.base.Scene`; :meth:`~LaneKeepingController.fast_law`
offers it to the environment's fused closed loop, which runs the same function inside one numba
call per decision period (same numbers, bit for bit).
"""

from __future__ import annotations

import numpy as np
from numba import njit
from pydantic import Field

from safe_rmm.config import Frozen
from safe_rmm.control.base import Controller, ControlResult, FastLaw, Scene
from safe_rmm.control.planner_kernels import blend_offset
from safe_rmm.sim.tracking import pursuit_steer

LANE_KEEPING = 0  # FastLaw.code of this controller


class SimpleConfig(Frozen):
    """The lane-keeping (``simple``) controller."""

    speed_gain: float = Field(1.5, gt=0, description="pull toward v_ref [1/s]")


@njit(cache=True, inline="always")
def lane_keeping(
    x,
    y,
    psi,
    v,
    lane,
    s,
    a_ref,
    v_ref,
    d0,
    s0,
    lc_len,
    speed_gain,
    a_min,
    a_max,
    wheelbase,
    steer_max,
    pts,
    cum,
    offsets,
):
    """Command (a [m/s^2], phi [rad]) of one CAV at (x, y [m], psi [rad], v [m/s]).

    ``a = clip(min(a_ref, speed_gain (v_ref - v)), a_min, a_max)``; ``phi`` by pure pursuit
    toward the reference path (offset ``blend_offset(s + lookahead, d0, s0, lc_len)`` from the
    centre of ``lane``) at the lookahead ``max(6, 0.9 v)`` m.
    """
    a = min(a_ref, speed_gain * (v_ref - v))
    a = min(max(a, a_min), a_max)
    d_ref = blend_offset(s + max(6.0, 0.9 * v), d0, s0, lc_len)
    phi = pursuit_steer(x, y, psi, v, lane, s, d_ref, pts, cum, offsets, wheelbase, steer_max)
    return a, phi


class LaneKeepingController(Controller):
    """Pure pursuit + capped reference acceleration.

    ``fusable``: whether :meth:`fast_law` may stand in for :meth:`control` (it is exactly
    :func:`lane_keeping`). A subclass that defines its own ``control`` is not fusable unless it
    says so (``fusable = True``), so the fused loop never bypasses a changed law.
    """

    name = "simple"
    fusable = True

    def __init_subclass__(cls, **kw) -> None:
        super().__init_subclass__(**kw)
        if "control" in vars(cls) and "fusable" not in vars(cls):
            cls.fusable = False

    def __init__(self, cfg: SimpleConfig | None = None) -> None:
        self.cfg = cfg or SimpleConfig()
        self._fast: tuple[SimpleConfig, FastLaw] | None = None

    def control(self, scene: Scene) -> list[ControlResult]:
        road, vc, gain = scene.road, scene.vehicle, self.cfg.speed_gain
        out = []
        for k, ref in enumerate(scene.refs):
            x, y, psi, v = scene.ego[k, :4]
            a, phi = lane_keeping(
                x,
                y,
                psi,
                v,
                ref.lane,
                scene.ego_s[k],
                ref.a_ref,
                ref.v_ref,
                ref.d0,
                ref.s0,
                ref.length,
                gain,
                vc.a_min,
                vc.a_max,
                vc.wheelbase,
                vc.steer_max,
                road.pts,
                road.cum,
                road.offsets,
            )
            out.append(ControlResult(np.array([a, phi])))
        return out

    def fast_law(self) -> FastLaw | None:
        if not self.fusable:
            return None
        if self._fast is None or self._fast[0] is not self.cfg:
            self._fast = (self.cfg, FastLaw(LANE_KEEPING, np.array([self.cfg.speed_gain])))
        return self._fast[1]
