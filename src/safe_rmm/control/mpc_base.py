"""The per-tick loop shared by the QP and NLP MPC-CBF controllers (paper IV-B).

:class:`MpcCbfBase` runs, each tick and for every CAV: the neighbour selection
(:class:`~safe_rmm.control.mpc_selection.MpcSelection`), the problem frozen around the previous
plan shifted by one tick (:func:`~safe_rmm.control.mpc_model.freeze`), the subclass's
:meth:`~MpcCbfBase.solve`, the check of the plan's *nonlinear* first-stage DT-CBF, the held
lane change (:func:`held_reference`), the first-stage fallback
(:mod:`~safe_rmm.control.fallback`) and, when all fail, full braking in lane
(:func:`fallback_command`); then the info record of each result. The QP subclass is
:class:`~safe_rmm.control.mpc.RobustMpcCbf`, the NLP one
:class:`~safe_rmm.control.nmpc.NonlinearMpcCbf`.
"""

from __future__ import annotations

import time

import numpy as np

from safe_rmm.control.barrier_config import STOP, BarrierConfig
from safe_rmm.control.base import CONTROL_TICK, ControlResult, Reference, Scene
from safe_rmm.control.fallback import first_stage_solve
from safe_rmm.control.mpc_model import (
    MpcConfig,
    ProblemData,
    TickConstants,
    freeze,
    tick_constants,
)
from safe_rmm.control.mpc_nominal import shift_inputs
from safe_rmm.control.mpc_selection import MpcSelection
from safe_rmm.control.mpc_slots import slot_count
from safe_rmm.control.neighbours import Selection
from safe_rmm.control.order import as_yielder
from safe_rmm.sim.dynamics import VehicleConfig
from safe_rmm.sim.tracking import pursuit_steer


def fallback_command(scene: Scene, k: int) -> np.ndarray:
    """(a_min, pursuit steering along the lane at the current lateral offset) for CAV ``k``.

    Holding the offset (rather than following a lane change's path) never steers a braking
    vehicle into a neighbour.
    """
    road, vc, ref = scene.road, scene.vehicle, scene.refs[k]
    x, y, psi, v = scene.ego[k, :4]
    phi = pursuit_steer(
        x,
        y,
        psi,
        v,
        ref.lane,
        float(scene.ego_s[k]),
        float(scene.ego_d[k]),
        road.pts,
        road.cum,
        road.offsets,
        vc.wheelbase,
        vc.steer_max,
    )
    return np.array([vc.a_min, phi])


def held_reference(ref: Reference, d: float) -> Reference:
    """``ref`` with the lane change paused: the path keeps the current offset ``d``."""
    return Reference(ref.lane, ref.a_ref, ref.v_ref, d, 1e9, 1.0)


class MpcCbfBase(MpcSelection):
    """Shared per-tick loop of the QP and NLP controllers: selection, warm start, fallback."""

    name = "mpc_cbf"

    def __init__(
        self,
        vehicle: VehicleConfig | None = None,
        cfg: MpcConfig | None = None,
        barrier: BarrierConfig | None = None,
    ) -> None:
        self.vehicle = vehicle or VehicleConfig()
        self.cfg = cfg or MpcConfig()
        self.barrier = barrier or BarrierConfig()
        self.wants_lane_reports = self.barrier.lane_reports != "none"
        self.plans: list[np.ndarray | None] = []
        self.last_tick: float | None = None
        self._constants: tuple[MpcConfig, BarrierConfig, VehicleConfig, TickConstants] | None = None

    def reset(self, n_agents: int, seed: int | None = None) -> None:
        self.plans = [None] * n_agents
        self.last_tick = None

    def nominal(self, k: int, scene: Scene, ref: Reference) -> np.ndarray:
        """Previous plan of CAV ``k`` shifted to now, or holding the current input."""
        n = self.cfg.horizon
        plan = self.plans[k] if k < len(self.plans) else None
        if plan is None:
            return np.tile([min(ref.a_ref, 0.0), scene.ego[k, 5]], (n, 1))
        return shift_inputs(plan, self.tick / self.cfg.dt)

    def control(self, scene: Scene) -> list[ControlResult]:
        if len(self.plans) != len(scene.refs):
            self.reset(len(scene.refs))
        self.tick = (
            CONTROL_TICK if self.last_tick is None else max(scene.time - self.last_tick, 0.0)
        )
        self.last_tick = scene.time
        t0 = time.perf_counter()
        commits = self.commits(scene)
        sels = self.selections(scene, commits=commits)
        t_sel = (time.perf_counter() - t0) / max(len(sels), 1)
        out, rank = [], self.priority(scene)
        for k, sel in enumerate(sels):
            t1 = time.perf_counter()
            status, us, extra, pd = self.solve_cav(k, scene, sel, commits, rank)
            intent = self.certify(k, scene, sel, commits, us, rank)
            if intent == "refused":  # solved again as a yielder
                assert rank is not None  # only an intent order refuses (for mypy)
                yielder = as_yielder(rank, int(scene.ego_index[k]), scene.intent_levels)
                sel = self.selections(scene, k, commits=commits, rank=yielder)
                status, us, extra, pd = self.solve_cav(k, scene, sel, commits, yielder)
            elapsed = time.perf_counter() - t1 + t_sel
            out.append(self.result(k, scene, pd, status, us, extra, elapsed))
            if intent is not None:
                out[-1].info["intent"] = intent
        return out

    def solve_cav(
        self, k: int, scene: Scene, sel: Selection, commits: dict[int, frozenset[int]], rank
    ):
        """(status, plan or None, extra, problem) of CAV ``k`` with the neighbours ``sel``;
        an unsafe lane change is held (re-selected with ``rank``)."""
        ref = scene.refs[k]
        changing = self.changing(scene, k)
        pd = self.problem(k, scene, ref, sel)
        if changing and self.target_lane_unsafe(scene, k, sel, pd):
            status, us, extra = "target_lane_unsafe", None, {}  # no need to solve it
        else:
            status, us, extra = self.checked_solve(k, scene, pd)
        if us is None and changing:  # an unsafe lane change waits
            ref = held_reference(ref, float(scene.ego_d[k]))
            held = self.selections(scene, k, changing=False, commits=commits, rank=rank)
            pd = self.problem(k, scene, ref, held)
            st2, us, extra = self.checked_solve(k, scene, pd)
            status = "lane_change_held" if us is not None else status
        if us is None and self.cfg.fallback != "brake":
            status, us, extra = first_stage_solve(self, k, scene, pd, status)
        return status, us, extra, pd

    def problem(self, k: int, scene: Scene, ref: Reference, sel: Selection) -> ProblemData:
        """CAV ``k``'s problem for ``ref`` and the neighbours ``sel``, frozen for this tick."""
        ubar = self.nominal(k, scene, ref)
        return freeze(scene.ego[k], ref, sel, ubar, scene.road, self.constants(scene.vehicle))

    def constants(self, vehicle: VehicleConfig) -> TickConstants:
        """The :class:`TickConstants` of this controller's configs and ``vehicle``, made again
        only when one of them is another object (the configs are frozen)."""
        made = self._constants  # holds the three objects, so no other can take their ids
        if (
            made is None
            or made[0] is not self.cfg
            or made[1] is not self.barrier
            or made[2] is not vehicle
        ):
            tc = tick_constants(self.cfg, self.barrier, vehicle, self.slots())
            made = self._constants = (self.cfg, self.barrier, vehicle, tc)
        return made[3]

    def checked_solve(self, k: int, scene: Scene, pd: ProblemData):
        """Solve ``pd`` and check the plan's nonlinear first-stage DT-CBF: (status, plan,
        extra); ``extra["min_b"]`` is the smallest predicted ellipse barrier of an accepted
        plan, ``extra["min_stop"]`` its smallest predicted stopping barrier."""
        status, us, extra = self.solve(k, pd)
        if us is not None and pd.active.any():
            check = pd.plan_check(us, self.cfg.dt, scene.vehicle.wheelbase, self.barrier.gamma)
            if check.residual < -self.cfg.cbf_tol:
                status, us = "nonlinear_cbf_violated", None
            else:
                if check.min_b < np.inf:  # an ellipse slot is active
                    extra["min_b"] = float(check.min_b)
                if check.min_stop < np.inf:  # the stopping slot is active
                    extra["min_stop"] = float(check.min_stop)
        return status, us, extra

    def result(self, k, scene, pd: ProblemData, status, us, extra, elapsed) -> ControlResult:
        """Accept the plan ``us`` or apply the fallback; fill the info record."""
        n_con = int((pd.active & (pd.par[:, 4] != STOP)).sum())  # vehicles, not the stop slot
        nan = float("nan")
        min_b = extra.get("min_b", nan) if us is not None else nan
        min_stop = extra.get("min_stop", nan) if us is not None else nan
        if us is None:
            u = fallback_command(scene, k)
            self.plans[k] = np.tile(u, (self.cfg.horizon, 1))
            fb = True
        else:
            u, fb = us[0].copy(), False
            self.plans[k] = us
        info = {
            "status": status,
            "fallback": fb,
            "solve_time": elapsed,
            "active_constraints": extra.get("active", 0),
            "min_predicted_b": min_b,
            "min_predicted_stop": min_stop,
            "n_constrained": n_con,
        }
        return ControlResult(u, status=status, fallback=fb, solve_time=elapsed, info=info)

    def slots(self) -> int:
        return slot_count(self.barrier)

    def heading_limit(self) -> float:
        """|psi - lane heading| bound [rad] of the plan, or -1 (``MpcConfig.heading_bound``
        off): the barrier's ``ego_heading_max`` less ``MpcConfig.heading_margin``."""
        if not self.cfg.heading_bound:
            return -1.0
        alpha = self.barrier.ego_heading_max - self.cfg.heading_margin
        if alpha <= 0.0:
            raise ValueError(
                "mpc.heading_margin must be below barrier ego_heading_max "
                f"({self.cfg.heading_margin} >= {self.barrier.ego_heading_max})"
            )
        return alpha

    @staticmethod
    def covered(pd: ProblemData) -> bool:
        """An ellipse box already covers the ego (b = -1): no direction improves ``b``."""
        act, kind, shift = pd.active.tolist(), pd.par[:, 4].tolist(), pd.shift.tolist()
        rows = zip(act, kind, shift, strict=True)
        return any(a and c != STOP and b <= -1.0 + 1e-9 for a, c, b in rows)

    def solve(self, k: int, pd: ProblemData):
        """Return (status, inputs (N, 2) or None, extra dict)."""
        raise NotImplementedError
