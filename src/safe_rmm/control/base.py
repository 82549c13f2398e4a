"""The controller interface and its small records.

Every control tick the environment hands a controller one :class:`Scene` (what the CAVs know:
their own exact states, the perceived states of everyone else, the references from the planner)
and gets one :class:`ControlResult` per CAV back. The truth of other vehicles never reaches a
controller.

A controller whose law is stateless, per CAV, and blind to other vehicles (the lane-keeping
controller) may also offer a :class:`FastLaw`: the environment then runs the whole decision period
(planner, law, truth model) in one numba call instead of calling :meth:`Controller.control` per
tick. Every other controller (MPC-CBF, PID, shield) keeps the default ``fast_law() -> None`` and is
called per tick through the generic path.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from safe_rmm.sim.dynamics import VehicleConfig
from safe_rmm.sim.road import Road

CONTROL_TICK = 0.05
"""Default controller tick [s] (``EnvConfig.control_period``; the paper authors' CARLA tick)."""


@dataclass(frozen=True)
class Reference:
    """Output of the planner z(x, a) for one CAV.

    The reference path is the centre line of ``lane`` shifted by the lateral offset
    ``d_ref(s) = d0 * (1 - smoothstep((s - s0) / length))`` [m] (a lane change when d0 != 0);
    ``a_ref`` [m/s^2] is the reference acceleration and ``v_ref`` [m/s] the speed cap.
    """

    lane: int
    a_ref: float
    v_ref: float
    d0: float = 0.0
    s0: float = 0.0
    length: float = 1.0

    def d_ref(self, s: np.ndarray | float) -> np.ndarray | float:
        u = np.clip((np.asarray(s) - self.s0) / self.length, 0.0, 1.0)
        return self.d0 * (1.0 - u * u * (3.0 - 2.0 * u))


@dataclass
class Scene:
    """What the CAVs know at one control tick.

    Attributes:
        ego: (n_cav, 6) exact own states (x, y, psi, v, a, phi) of the CAVs.
        ego_index: (n_cav,) world indices of the CAVs.
        ego_lane, ego_s, ego_d: (n_cav,) lane, arc length and offset of each CAV.
        others: (n_cav, n, 4) perceived (x, y, vx, vy) of every vehicle as seen by each CAV
            (row ``ego_index[i]`` of ``others[i]`` is exact).
        kind: (n,) 0 CAV, 1 HDV; length, width: (n,) body sizes [m].
        refs: one :class:`Reference` per CAV.
        road: the road; time: simulation time [s]; vehicle: physical parameters.
        lane_reports: (n, n_lanes) V2V/V2I lane reports (band half-widths [m], 0: not there;
            :mod:`safe_rmm.control.lane_reports`), given when the controller asks for them
            (:attr:`Controller.wants_lane_reports`), else None.
        intent: (n_cav,) int V2V intent levels of the CAV-CAV crossing order under the
            coordinated action set (:mod:`safe_rmm.control.order`), None under ``paper``
            (the index rule); intent_levels: how many levels there are (the last is *yield*).
    """

    ego: np.ndarray
    ego_index: np.ndarray
    ego_lane: np.ndarray
    ego_s: np.ndarray
    ego_d: np.ndarray
    others: np.ndarray
    kind: np.ndarray
    length: np.ndarray
    width: np.ndarray
    refs: list[Reference]
    road: Road
    time: float
    vehicle: VehicleConfig
    lane_reports: np.ndarray | None = None
    intent: np.ndarray | None = None
    intent_levels: int = 2


@dataclass
class ControlResult:
    """A controller's answer for one CAV: the command and how it was obtained.

    ``u`` = (a [m/s^2], phi [rad]); ``fallback`` is True when the safe fallback was applied (it is
    penalised by the p^MPC reward term); ``info`` goes to ``infos[agent]["controller"]``.
    """

    u: np.ndarray
    status: str = "ok"
    fallback: bool = False
    solve_time: float = 0.0
    info: dict = field(default_factory=dict)

    def as_info(self) -> dict:
        """``infos[agent]["controller"]``: status, fallback, solve time [s] and ``info``."""
        return {
            "status": self.status,
            "fallback": self.fallback,
            "solve_time": self.solve_time,
            **self.info,
        }


@dataclass(frozen=True)
class FastLaw:
    """A controller law the fused closed loop (:mod:`safe_rmm.control.fused`) can run.

    ``code`` names the numba law (e.g. :data:`safe_rmm.control.simple.LANE_KEEPING`) and
    ``params`` (p,) float64 are its parameters. The law must give exactly what
    :meth:`Controller.control` gives, never fall back, and ignore the other vehicles.
    """

    code: int
    params: np.ndarray


ActionMask = Callable[[Scene, int, np.ndarray], np.ndarray]
"""``action_mask(scene, k, base_mask) -> mask``: the high-level actions CAV ``k`` may take,
given the planner's ``base_mask`` (n_actions,) int8 (a controller removes those it cannot execute
safely)."""


class Controller:
    """Interface of every low-level controller.

    Besides :meth:`control`, a controller declares what else it offers by explicit attributes,
    which the environment reads (never by comparing methods):

    * ``wants_lane_reports``: True when it reads :attr:`Scene.lane_reports` (the environment then
      fills them);
    * ``action_mask``: None (the planner's mask stands), or an :data:`ActionMask` method that
      restricts it (MCP's shield, the MPC's lane changes define one);
    * :meth:`fast_law`: a :class:`FastLaw` for the fused closed loop, or None.
    """

    name = "controller"
    wants_lane_reports = False
    action_mask: ActionMask | None = None

    def reset(self, n_agents: int, seed: int | None = None) -> None:
        """Forget any warm-start or integrator state (called at every episode start)."""

    def control(self, scene: Scene) -> list[ControlResult]:
        """One command per CAV for the current tick."""
        raise NotImplementedError

    def fast_law(self) -> FastLaw | None:
        """The optional fused fast path (see :class:`FastLaw`); None: use :meth:`control`."""
        return None
