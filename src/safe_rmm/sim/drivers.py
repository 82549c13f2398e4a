"""Human-driven vehicle (HDV) behaviours: IDM, MOBIL, red-light runners, stop-and-go.

HDVs see the true state (they are not perceived by anyone here; they perceive). Each control tick
:meth:`HdvDrivers.commands` returns (a, phi) commands for every HDV; the truth model then applies
actuator lag and limits exactly as for the CAVs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit
from pydantic import Field

from safe_rmm.config import Frozen
from safe_rmm.sim.mobil import mobil_step
from safe_rmm.sim.tracking import idm_accel, pursuit_steer

IDM, RUNNER, STOP_GO = 0, 1, 2
BEHAVIOURS = {"idm": IDM, "runner": RUNNER, "stop_go": STOP_GO}


class DriverConfig(Frozen):
    """IDM / MOBIL parameters shared by all HDVs (Treiber 2000, Kesting 2007)."""

    idm_a_max: float = Field(1.5, gt=0, description="IDM maximum acceleration [m/s^2]")
    idm_b: float = Field(3.0, gt=0, description="IDM comfortable deceleration [m/s^2]")
    idm_headway: float = Field(1.2, gt=0, description="IDM desired time headway [s]")
    idm_s0: float = Field(2.0, ge=0, description="IDM jam distance [m]")
    idm_delta: float = Field(4.0, gt=0, description="IDM acceleration exponent")
    mobil: bool = Field(False, description="enable MOBIL lane changes (off in the paper)")
    mobil_politeness: float = Field(0.3, ge=0, le=1)
    mobil_threshold: float = Field(0.2, ge=0, description="incentive threshold [m/s^2]")
    mobil_b_safe: float = Field(4.0, gt=0, description="max imposed braking [m/s^2]")
    lane_change_time: float = Field(3.0, gt=0, description="duration of an HDV lane change [s]")
    runner_gain: float = Field(2.0, gt=0, description="speed-hold gain of red-light runners [1/s]")


@dataclass
class StopGo:
    """Stop-and-go script: cruise, brake hard at ``t_brake`` to ``v_stop``, hold, re-accelerate.

    The re-acceleration is IDM with ``reaccel`` as its maximum acceleration (so it starts at
    ``reaccel`` and still respects a leader), until the desired speed is back.
    """

    t_brake: float
    decel: float
    v_stop: float
    hold: float
    reaccel: float


@njit(cache=True)
def _smoothstep(u):
    u = min(max(u, 0.0), 1.0)
    return u * u * (3.0 - 2.0 * u)


@njit(cache=True)
def hdv_kernel(
    t,
    state,
    idx,
    behaviour,
    v_des,
    leader,
    gap,
    lanes,
    s,
    lc_d0,
    lc_t0,
    lc_dur,
    sg,
    phase,
    phase_t,
    idm,
    a_min,
    a_max,
    wheelbase,
    steer_max,
    pts,
    cum,
    offsets,
):
    """Commands (len(idx), 2) for the HDVs ``idx``; updates the stop-and-go ``phase`` in place.

    ``sg`` = (t_brake, decel, v_stop, hold, reaccel); ``idm`` = (a, b, T, s0, delta, runner gain).
    """
    out = np.zeros((len(idx), 2))
    for k in range(len(idx)):
        i = idx[k]
        v = state[i, 3]
        j = leader[i]
        v_lead = state[j, 3] if j >= 0 else 0.0
        a_idm = idm_accel(
            v, v_lead, gap[i], v_des[k], idm[0], idm[1], idm[2], idm[3], idm[4], j >= 0
        )
        if behaviour[k] == RUNNER:
            a = idm[5] * (v_des[k] - v)
        elif behaviour[k] == STOP_GO:
            if phase[k] == 0 and t >= sg[0]:
                phase[k], phase_t[k] = 1, t
            elif phase[k] == 1 and v <= sg[2]:
                phase[k], phase_t[k] = 2, t
            elif phase[k] == 2 and t >= phase_t[k] + sg[3]:
                phase[k], phase_t[k] = 3, t
            elif phase[k] == 3 and v >= v_des[k] - 0.2:
                phase[k], phase_t[k] = 4, t
            if phase[k] == 1:
                a = min(-sg[1], a_idm)
            elif phase[k] == 2:
                a = min(2.0 * (sg[2] - v), a_idm)
            elif phase[k] == 3:
                a = idm_accel(
                    v, v_lead, gap[i], v_des[k], sg[4], idm[1], idm[2], idm[3], idm[4], j >= 0
                )
            else:
                a = a_idm
        else:
            a = a_idm
        out[k, 0] = min(max(a, a_min), a_max)
        d_ref = lc_d0[k] * (1.0 - _smoothstep((t - lc_t0[k]) / lc_dur))
        out[k, 1] = pursuit_steer(
            state[i, 0],
            state[i, 1],
            state[i, 2],
            v,
            lanes[i],
            s[i],
            d_ref,
            pts,
            cum,
            offsets,
            wheelbase,
            steer_max,
        )
    return out


class HdvDrivers:
    """Behaviour state of every HDV in a world.

    Args:
        idx: (m,) world indices of the HDVs.
        behaviour: (m,) codes from :data:`BEHAVIOURS`.
        v_des: (m,) desired speeds [m/s].
        stop_go: the stop-and-go script (used by ``STOP_GO`` vehicles).
        cfg: IDM / MOBIL parameters.
    """

    def __init__(
        self,
        idx: np.ndarray,
        behaviour: np.ndarray,
        v_des: np.ndarray,
        stop_go: StopGo | None,
        cfg: DriverConfig,
    ) -> None:
        self.idx = np.asarray(idx, dtype=np.int64)
        self.behaviour = np.asarray(behaviour, dtype=np.int64)
        self.v_des = np.asarray(v_des, dtype=np.float64)
        self.cfg = cfg
        sg = stop_go or StopGo(np.inf, 0.0, 0.0, 0.0, 0.0)
        self.sg = np.array([sg.t_brake, sg.decel, sg.v_stop, sg.hold, sg.reaccel])
        m = len(self.idx)
        self.phase = np.zeros(m, dtype=np.int64)
        self.phase_t = np.zeros(m)
        self.lc_d0 = np.zeros(m)
        self.lc_t0 = np.zeros(m)
        self.idm = np.array(
            [cfg.idm_a_max, cfg.idm_b, cfg.idm_headway, cfg.idm_s0, cfg.idm_delta, cfg.runner_gain]
        )
        self._next_mobil = 0.0

    def commands(self, world) -> np.ndarray:
        """(m, 2) commands (a [m/s^2], phi [rad]) for the HDVs at the world's current time."""
        if self.cfg.mobil and world.time >= self._next_mobil:
            self._next_mobil = world.time + 1.0
            mobil_step(self, world, self.behaviour == IDM)
        vc, road = world.vehicle, world.road
        return hdv_kernel(
            world.time,
            world.state,
            self.idx,
            self.behaviour,
            self.v_des,
            world.leader,
            world.gap,
            world.lane,
            world.s,
            self.lc_d0,
            self.lc_t0,
            self.cfg.lane_change_time,
            self.sg,
            self.phase,
            self.phase_t,
            self.idm,
            vc.a_min,
            vc.a_max,
            vc.wheelbase,
            vc.steer_max,
            road.pts,
            road.cum,
            road.offsets,
        )
