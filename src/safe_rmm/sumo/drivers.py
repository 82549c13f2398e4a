"""HDV behaviours in SUMO terms: vehicle types, red-light runners, stop-and-go, crash braking.

* IDM HDVs: SUMO's own car-following model (``IDM`` with the ``drivers`` section's parameters,
  or ``Krauss``) and, when ``drivers.mobil`` is on, SUMO's lane-change model (LC2013, lane
  changes lasting ``drivers.lane_change_time``); otherwise they keep their lanes, as in the paper.
  Their desired speed is their ``maxSpeed``.
* Red-light runners: speed mode :data:`RUNNER_MODE` (only SUMO's acceleration and deceleration
  limits apply: no safe speed towards a leader, no right of way, no red light) and
  ``setSpeed(v_des)``: they drive through the red light at their speed (about 10 m/s) and react
  to nobody, as the built-in runner does.
* Stop-and-go: the built-in script, commanded by ``setSpeed``: brake at ``decel`` (capped at the
  vehicle's braking limit, as the built-in truth model caps it; speed mode :data:`BRAKE_MODE`
  keeps the safe speed towards a leader) down to ``v_stop``, hold it for ``hold`` s, then SUMO's
  car-following with ``reaccel`` as its maximum acceleration (``setAccel``) until the desired
  speed is back, then the normal one.
* Crashed HDVs brake at the vehicle's ``a_min`` to a stop and stay there (speed mode 0).
"""

from __future__ import annotations

import numpy as np

from safe_rmm.sim.drivers import RUNNER, STOP_GO, DriverConfig, StopGo
from safe_rmm.sim.dynamics import VehicleConfig
from safe_rmm.sumo.config import SumoConfig

DEFAULT_MODE = 31  # SUMO's default speed mode: every check on
RUNNER_MODE = 0b100110  # max accel + max decel limits; disregard right of way in the junction
BRAKE_MODE = 0b011011  # default without the max-deceleration limit
FREE_MODE = 0  # the commanded speed exactly (CAVs, crashed HDVs)
NO_LANE_CHANGES = 0  # lane-change mode: none at all


def vtypes_xml(vehicle: VehicleConfig, drivers: DriverConfig, cfg: SumoConfig) -> str:
    """A SUMO additional file with the vehicle types ``hdv`` and ``cav`` (our body and limits)."""
    body = (
        f'vClass="passenger" length="{vehicle.length}" width="{vehicle.width}" '
        f'maxSpeed="{vehicle.v_max}" speedFactor="1" speedDev="0" '
        f'emergencyDecel="{-vehicle.a_min}"'
    )
    if cfg.car_following == "IDM":
        cf = (
            f'carFollowModel="IDM" accel="{drivers.idm_a_max}" decel="{drivers.idm_b}" '
            f'tau="{drivers.idm_headway}" minGap="{drivers.idm_s0}" delta="{drivers.idm_delta}"'
        )
    else:
        cf = (
            f'carFollowModel="Krauss" accel="{drivers.idm_a_max}" decel="{drivers.idm_b}" '
            f'tau="{drivers.idm_headway}" minGap="{drivers.idm_s0}" sigma="{cfg.sigma}"'
        )
    return (
        "<additional>\n"
        f'    <vType id="hdv" {body} {cf} lcKeepRight="0" color="0.9,0.6,0.1"/>\n'
        f'    <vType id="cav" {body} accel="{vehicle.a_max}" decel="{-vehicle.a_min}" '
        'minGap="0" color="0.1,0.5,0.9"/>\n'
        "</additional>\n"
    )


class SumoDrivers:
    """Script state of the HDVs of one SUMO episode, and their per-tick SUMO commands.

    Args:
        ids: (m,) SUMO ids of the HDVs.
        behaviour: (m,) codes of :data:`safe_rmm.sim.drivers.BEHAVIOURS`.
        v_des: (m,) desired speeds [m/s].
        stop_go: the stop-and-go script (for ``STOP_GO`` vehicles).
        cfg, vehicle: IDM / MOBIL parameters and the vehicle limits.
    """

    def __init__(
        self,
        ids: list[str],
        behaviour: np.ndarray,
        v_des: np.ndarray,
        stop_go: StopGo | None,
        cfg: DriverConfig,
        vehicle: VehicleConfig,
    ) -> None:
        self.ids, self.cfg, self.vehicle = list(ids), cfg, vehicle
        self.behaviour = np.asarray(behaviour, dtype=np.int64)
        self.v_des = np.asarray(v_des, dtype=np.float64)
        self.stop_go = stop_go
        self.phase = np.zeros(len(self.ids), dtype=np.int64)
        self.phase_t = np.zeros(len(self.ids))
        self._crash_mode = np.zeros(len(self.ids), dtype=bool)

    def setup(self, veh) -> None:
        """Initial per-vehicle settings (``veh``: the libsumo ``vehicle`` domain)."""
        for k, vid in enumerate(self.ids):
            veh.setMaxSpeed(vid, max(float(self.v_des[k]), 1e-3))
            if not self.cfg.mobil:
                veh.setLaneChangeMode(vid, NO_LANE_CHANGES)
            if self.behaviour[k] == RUNNER:
                veh.setSpeedMode(vid, RUNNER_MODE)
                veh.setSpeed(vid, float(self.v_des[k]))

    def command(self, veh, t: float, speed: np.ndarray, crashed: np.ndarray, dt: float) -> None:
        """Commands for the SUMO step from time ``t`` [s] to ``t + dt``, from the HDVs' speeds
        (m,) [m/s] and crash flags (m,) at ``t``."""
        for k, vid in enumerate(self.ids):
            if crashed[k]:
                if not self._crash_mode[k]:
                    veh.setSpeedMode(vid, FREE_MODE)
                    self._crash_mode[k] = True
                veh.setSpeed(vid, max(float(speed[k]) + self.vehicle.a_min * dt, 0.0))
            elif self.behaviour[k] == STOP_GO:
                self._stop_go(veh, k, vid, t, float(speed[k]), dt)

    def _stop_go(self, veh, k: int, vid: str, t: float, v: float, dt: float) -> None:
        """The phases of :func:`safe_rmm.sim.drivers.hdv_kernel`: 0 cruise, 1 brake, 2 hold,
        3 re-accelerate, 4 cruise again; transitions on the same conditions."""
        sg, ph = self.stop_go, self.phase[k]
        if ph == 0 and t >= sg.t_brake:
            self.phase[k], self.phase_t[k] = 1, t
            veh.setSpeedMode(vid, BRAKE_MODE)
        elif ph == 1 and v <= sg.v_stop:
            self.phase[k], self.phase_t[k] = 2, t
            veh.setSpeedMode(vid, DEFAULT_MODE)
        elif ph == 2 and t >= self.phase_t[k] + sg.hold:
            self.phase[k], self.phase_t[k] = 3, t
            veh.setSpeed(vid, -1.0)  # back to car-following, with the re-acceleration
            veh.setAccel(vid, sg.reaccel)
        elif ph == 3 and v >= self.v_des[k] - 0.2:
            self.phase[k], self.phase_t[k] = 4, t
            veh.setAccel(vid, self.cfg.idm_a_max)
        if self.phase[k] == 1:
            decel = min(sg.decel, -self.vehicle.a_min)
            veh.setSpeed(vid, max(v - decel * dt, sg.v_stop))
        elif self.phase[k] == 2:
            veh.setSpeed(vid, sg.v_stop)
