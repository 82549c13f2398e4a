"""PID tracking controller: the low level of the MP baseline (and of MCP, under the shield).

Longitudinal: a PID on the speed error ``e = v_target - v`` [m/s]. The target speed integrates the
reference acceleration and is capped by the reference speed (the planner's semantics: the action
sets ``a_ref``, the road sets the cap ``v_ref``)::

    ramp <- min(v_target + a_ref * dt, v_ref),   v_target <- min(ramp, v + target_lead)
    a = clip(a_ff + kp e + ki I + kd (a_ff - a_meas), a_min, a_max),   a_ff = d ramp / dt

so ``KEEP_LANE_MAX`` ramps to ``v_ref`` at ``a_max`` and ``KL_0`` (``a_ref = 0``) holds the speed
it has. The feed-forward ``a_ff`` is the target's own rate; the derivative acts on the measured
acceleration (no derivative kick). Anti-windup has two layers: conditional integration (the
integrator freezes while the output is saturated, or overridden by a shield, in the direction of
the error) with a clamp ``|ki I| <= integral_limit``, and the leash ``v_target <= v + target_lead``
that keeps the reference itself from running away while the vehicle is held back (the integrator
also freezes while the leash binds).

Lateral: pure pursuit (:func:`safe_rmm.sim.tracking.pursuit_steer`) toward the reference path (the
lane centre shifted by ``Reference.d_ref``), looking ``max(6, 0.9 v)`` m ahead.

It ignores every other vehicle.
"""

from __future__ import annotations

import numpy as np
from pydantic import Field

from safe_rmm.config import Frozen
from safe_rmm.control.base import CONTROL_TICK, Controller, ControlResult, Reference, Scene
from safe_rmm.sim.tracking import pursuit_steer


class PidConfig(Frozen):
    """Gains and limits of the speed PID (SI units)."""

    kp: float = Field(1.5, ge=0, description="proportional gain [1/s]")
    ki: float = Field(0.4, ge=0, description="integral gain [1/s^2]")
    kd: float = Field(0.05, ge=0, description="derivative gain on the acceleration error [-]")
    integral_limit: float = Field(2.0, ge=0, description="bound on |ki * I| [m/s^2]")
    anti_windup: bool = Field(True, description="conditional integration + integrator clamp")
    target_lead: float = Field(2.0, gt=0, description="max v_target - v [m/s] (reference leash)")
    dt: float = Field(
        CONTROL_TICK, gt=0, description="tick [s] used when the scene time gives none"
    )


class PidController(Controller):
    """Per-CAV speed PID + pure-pursuit steering.

    State per CAV (arrays of shape (n_agents,)): ``v_target`` [m/s], integrator ``integ`` [m],
    and the last tick's unsaturated output and integrator increment (for :meth:`applied`).
    """

    name = "pid"

    def __init__(self, cfg: PidConfig | None = None) -> None:
        self.cfg = cfg or PidConfig()
        self.reset(0)

    def reset(self, n_agents: int, seed: int | None = None) -> None:
        self.v_target = np.full(n_agents, np.nan)
        self.integ = np.zeros(n_agents)
        self.a_out = np.zeros(n_agents)
        self.step_inc = np.zeros(n_agents)
        self.err = np.zeros(n_agents)
        self.t_last: float | None = None

    def control(self, scene: Scene) -> list[ControlResult]:
        n = len(scene.refs)
        if len(self.v_target) != n:
            self.reset(n)
        dt = self._dt(scene.time)
        out = []
        for k, ref in enumerate(scene.refs):
            a, info = self._speed(k, scene.ego[k], ref, dt, scene.vehicle)
            phi = self.steer(scene, k)
            out.append(ControlResult(np.array([a, phi]), info=info))
        return out

    def steer(self, scene: Scene, k: int) -> float:
        """Pure-pursuit steering [rad] of CAV ``k`` toward its reference path."""
        road, vc, ref = scene.road, scene.vehicle, scene.refs[k]
        x, y, psi, v = scene.ego[k, :4]
        s = float(scene.ego_s[k])
        d_ref = float(ref.d_ref(s + max(6.0, 0.9 * v)))
        return float(
            pursuit_steer(
                x,
                y,
                psi,
                v,
                ref.lane,
                s,
                d_ref,
                road.pts,
                road.cum,
                road.offsets,
                vc.wheelbase,
                vc.steer_max,
            )
        )

    def applied(self, k: int, a: float) -> None:
        """Tell the PID that CAV ``k`` got acceleration ``a`` [m/s^2] instead of its own output.

        When the override pushes against the error (e.g. a shield brakes while ``e > 0``) this
        tick's integration is undone, as for actuator saturation.
        """
        if not self.cfg.anti_windup:
            return
        pushed = a - self.a_out[k]
        if abs(pushed) > 1e-6 and pushed * self.err[k] < 0:
            self.integ[k] -= self.step_inc[k]
            self.step_inc[k] = 0.0

    # ------------------------------------------------------------------ internals
    def _dt(self, time: float) -> float:
        dt = self.cfg.dt if self.t_last is None or time <= self.t_last else time - self.t_last
        self.t_last = time
        return dt

    def _speed(self, k: int, ego: np.ndarray, ref: Reference, dt: float, vc) -> tuple[float, dict]:
        """Acceleration command [m/s^2] of CAV ``k`` (ego = (x, y, psi, v, a, phi))."""
        cfg = self.cfg
        v, a_meas = float(ego[3]), float(ego[4])
        old = self.v_target[k] if np.isfinite(self.v_target[k]) else min(v, ref.v_ref)
        ramp = max(min(old + max(ref.a_ref, 0.0) * dt, ref.v_ref), 0.0)
        a_ff = float(np.clip((ramp - old) / dt, vc.a_min, vc.a_max))
        target = min(ramp, v + cfg.target_lead)
        held = target < ramp  # the leash binds: the vehicle is held back
        e = target - v
        inc = e * dt
        lim = cfg.integral_limit / cfg.ki if cfg.ki > 0 else 0.0
        lim = lim if cfg.anti_windup else np.inf
        integ = float(np.clip(self.integ[k] + inc, -lim, lim))
        u = a_ff + cfg.kp * e + cfg.ki * integ + cfg.kd * (a_ff - a_meas)
        a = float(np.clip(u, vc.a_min, vc.a_max))
        if cfg.anti_windup and (held or (a != u and (u - a) * e > 0)):
            integ = self.integ[k]  # saturated (or held) in the direction of the error: freeze
        self.step_inc[k] = integ - self.integ[k]
        self.integ[k], self.v_target[k], self.a_out[k], self.err[k] = integ, target, a, e
        return a, {"v_target": target, "integral": cfg.ki * integ}
