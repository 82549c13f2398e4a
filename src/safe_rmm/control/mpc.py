"""Robust MPC with discrete-time CBF and soft CLFs, solved as sparse QPs with OSQP (paper IV-B).

Each tick, for every CAV: select the constrained neighbours from the perceived states
(:mod:`~safe_rmm.control.neighbours`), freeze the problem (:func:`~safe_rmm.control.mpc_model.
prepare`) around the previous plan shifted by one tick, then ``sqp_iters`` times linearise into
the QP of :mod:`~safe_rmm.control.mpc_qp` (one OSQP problem per CAV, built once, updated) and
solve. The plan keeps the ego heading within ``BarrierConfig.ego_heading_max`` less
``MpcConfig.heading_margin`` of its lane (the heading the ellipses' coverage assumes; without
the bound the QP could "escape" a barrier by steering out of its lane). A result counts only if
OSQP reports a clean ``solved``, the linearised constraints hold
and the *nonlinear* DT-CBF of the first stage holds within ``cbf_tol``. Besides the ellipse of
each neighbour, one slot holds the stopping-distance barrier (``BarrierConfig.stopping``): the
ego must be able to stop behind the worst-case stopping point of the vehicles ahead on its
way. If a lane change is under way and its problem fails (or, without solving it, a
target-lane vehicle is already inside its worst-case ellipse), the change is held for this
tick (path at the current lateral offset, target-lane cases dropped, the corridor the band
where the ego is; status ``lane_change_held``). Otherwise the fallback applies: full braking
in lane (``a_min``, pure-pursuit steering along the lane at the current offset), flagged
``fallback=True`` (penalised by the reward's p^MPC term), and the next tick is linearised
around braking. ``MpcConfig(fallback="first_stage")`` first tries the problem with the barriers
kept for the first stage only (:mod:`~safe_rmm.control.fallback`).

So that a policy is not offered a change that could only wait, :meth:`~MpcCbfBase.action_mask`
removes the lane changes whose target lane fails that check now, as MCP's shield removes the
changes it cannot start. A held change is costly beyond the wait: the CAV is reported on the
target lane (V2V) from the moment it asks, so the vehicles there must keep clear of it.

Construct as ``RobustMpcCbf(vehicle, MpcConfig(...), BarrierConfig(...))``;
``MpcConfig(robust=False)`` gives the non-robust ``mpc`` (epsilon = 0).

Under the coordinated action set (``Scene.intent``) the CAV-CAV crossing order comes from the
shared intents, and a *go* that reorders the index rule is certified here
(:mod:`safe_rmm.control.order`): refused, the CAV is solved again as a yielder and its info
says ``intent = "refused"``.
"""

from __future__ import annotations

import time

import numpy as np

from safe_rmm.control.actions import CHANGE_LANE_LEFT, CHANGE_LANE_RIGHT
from safe_rmm.control.barrier import LANE_FRONT, LANE_REAR, STOP, BarrierConfig
from safe_rmm.control.base import CONTROL_TICK, Controller, ControlResult, Reference, Scene
from safe_rmm.control.crossings import committed_lanes
from safe_rmm.control.fallback import first_stage_solve
from safe_rmm.control.mpc_bicycle import rollout
from safe_rmm.control.mpc_dense import DenseQpSolver
from safe_rmm.control.mpc_layout import QpConstants
from safe_rmm.control.mpc_model import MpcConfig, ProblemData, prepare
from safe_rmm.control.mpc_nominal import shift_inputs
from safe_rmm.control.mpc_qp import QpSolver
from safe_rmm.control.mpc_slots import slot_count
from safe_rmm.control.neighbours import Selection, select
from safe_rmm.control.order import as_yielder, gained, may_gain, ranks
from safe_rmm.control.selection_inputs import ON_CENTRE, EgoView, Seen, SelectContext
from safe_rmm.sim.dynamics import VehicleConfig
from safe_rmm.sim.road import project_points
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


class MpcCbfBase(Controller):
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

    def reset(self, n_agents: int, seed: int | None = None) -> None:
        self.plans = [None] * n_agents
        self.last_tick = None

    def commits(self, scene: Scene) -> dict[int, frozenset[int]]:
        """World index of every CAV -> the lanes it is committed to cross (its V2V bit)."""
        bc, vc = self.barrier, scene.vehicle
        return {
            int(i): committed_lanes(
                scene.road,
                int(scene.ego_lane[k]),
                float(scene.ego_s[k]),
                float(scene.ego[k, 3]),
                bc,
                vc,
            )
            for k, i in enumerate(scene.ego_index)
        }

    @staticmethod
    def priority(scene: Scene) -> np.ndarray | None:
        """(n,) intent levels of the CAV order (:mod:`~safe_rmm.control.order`), or None."""
        if scene.intent is None:
            return None
        return ranks(len(scene.kind), scene.ego_index, scene.intent)

    def selections(
        self,
        scene: Scene,
        only: int | None = None,
        changing: bool | None = None,
        commits: dict[int, frozenset[int]] | None = None,
        rank=False,
    ):
        """Constrained neighbours of every CAV (or of CAV ``only``): perceived states, shared
        commit bits (computed here unless given); ``changing`` overrides whether a lane change
        is under way; ``rank`` the CAV order's levels (False: the scene's, None: the index
        rule)."""
        bc, vc = self.selection_barrier(), scene.vehicle
        commits = self.commits(scene) if commits is None else commits
        rank = self.priority(scene) if rank is False else rank
        ctx = SelectContext(scene.road, bc, vc)
        out = [
            select(
                EgoView(
                    scene.ego[k],
                    int(i),
                    int(scene.ego_lane[k]),
                    float(scene.ego_s[k]),
                    float(scene.ego_d[k]),
                    self.changing(scene, k) if changing is None else changing,
                ),
                Seen(scene.others[k], scene.kind, commits, scene.lane_reports, rank),
                ctx,
            )
            for k, i in enumerate(scene.ego_index)
            if only is None or k == only
        ]
        return out[0] if only is not None else out

    @staticmethod
    def changing(scene: Scene, k: int, offset: float = ON_CENTRE) -> bool:
        """A lane change is under way (planner) or the CAV is still off its lane centre."""
        return scene.refs[k].d0 != 0.0 or abs(float(scene.ego_d[k])) > offset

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

    def certify(
        self, k: int, scene: Scene, sel: Selection, commits: dict[int, frozenset[int]], us, rank
    ) -> str | None:
        """CAV ``k``'s intent outcome (:mod:`~safe_rmm.control.order`): None under the index
        rule; ``"go"`` / ``"yield"`` by its level; ``"refused"`` for a *go* that reorders the
        index rule while its worst-case crossing barrier on a CAV it would pass is negative
        now, or while its problem with the go order fails (``us`` None)."""
        if rank is None:
            return None
        i = int(scene.ego_index[k])
        label = "yield" if rank[i] == scene.intent_levels - 1 else "go"
        if not may_gain(rank, i, scene.ego_index):
            return label
        by_index = self.selections(scene, k, commits=commits, rank=None)
        lost = gained(by_index, sel)
        if not lost:
            return label
        if us is None:
            return "refused"
        vals = by_index.worst_values(
            np.asarray(scene.ego[k, :4], float), self.selection_barrier().epsilon, self.barrier.mode
        )
        return label if vals[lost].min() >= 0.0 else "refused"

    def action_mask(self, scene: Scene, k: int, base_mask: np.ndarray) -> np.ndarray:
        """``base_mask`` minus the lane changes this controller would hold at once: those whose
        target lane has a vehicle inside its worst-case ellipse now (:meth:`target_lane_unsafe`
        on the neighbours the change would have). Such a change cannot start, and while it
        waits the CAV is reported on the target lane, which makes the vehicles there brake."""
        mask = np.asarray(base_mask, dtype=np.int8).copy()
        lane = scene.road.lanes[int(scene.ego_lane[k])]
        xy = np.asarray(scene.ego[k, :2], dtype=float)[None, :]
        commits = None
        for act, target in ((CHANGE_LANE_LEFT, lane.left), (CHANGE_LANE_RIGHT, lane.right)):
            if not mask[act] or target < 0:
                continue
            commits = self.commits(scene) if commits is None else commits
            tl = scene.road.lanes[target]
            s_t, d_t, _ = project_points(xy, tl.points, tl.cum_s)
            sel = self.change_selection(scene, k, target, float(s_t[0]), float(d_t[0]), commits)
            if self.target_lane_unsafe(scene, k, sel):
                mask[act] = 0
        return mask

    def change_selection(
        self,
        scene: Scene,
        k: int,
        target: int,
        s_t: float,
        d_t: float,
        commits: dict[int, frozenset[int]],
    ) -> Selection:
        """The constrained neighbours CAV ``k`` would have if it started a change to lane
        ``target`` now (at arc length ``s_t`` and offset ``d_t`` [m] on it)."""
        return select(
            EgoView(scene.ego[k], int(scene.ego_index[k]), target, s_t, d_t, True),
            Seen(scene.others[k], scene.kind, commits, scene.lane_reports),
            SelectContext(scene.road, self.selection_barrier(), scene.vehicle),
        )

    def selection_barrier(self) -> BarrierConfig:
        """The barrier config of the neighbour selection: epsilon 0 for the non-robust MPC."""
        if self.cfg.robust:
            return self.barrier
        return self.barrier.model_copy(update={"epsilon": (0.0, 0.0, 0.0, 0.0)})

    def target_lane_unsafe(
        self, scene: Scene, k: int, sel: Selection, pd: ProblemData | None = None
    ) -> bool:
        """True when a target-lane vehicle is already inside its (worst-case) ellipse now.

        The DT-CBF only asks a negative barrier to recover, which lets a lane change start
        beside a vehicle; such a change must wait until the gap is safe. The worst case is
        always over the robust box (also for the non-robust controller); ``pd`` (prepared from
        ``sel`` with that box) provides the values without recomputing them.
        """
        lc = [n for n, nb in enumerate(sel.neighbours) if nb.case in (LANE_FRONT, LANE_REAR)]
        if not lc:
            return False
        if pd is not None and self.cfg.robust and pd.b0 is not None:
            vals = pd.b0
        else:
            vals = sel.worst_values(
                np.asarray(scene.ego[k, :4], float), self.barrier.epsilon, self.barrier.mode
            )
        return bool(vals[lc].min() < 0.0)

    def problem(self, k: int, scene: Scene, ref: Reference, sel: Selection) -> ProblemData:
        """CAV ``k``'s problem for ``ref`` and the neighbours ``sel``, frozen for this tick."""
        return prepare(
            scene.ego[k],
            ref,
            sel,
            self.nominal(k, scene, ref),
            scene.road,
            self.cfg,
            self.barrier,
            scene.vehicle,
            self.slots(),
        )

    def checked_solve(self, k: int, scene: Scene, pd: ProblemData):
        """Solve ``pd`` and check the plan's nonlinear first-stage DT-CBF: (status, plan,
        extra); ``extra["min_b"]`` is the smallest predicted ellipse barrier of an accepted
        plan, ``extra["min_stop"]`` its smallest predicted stopping barrier."""
        status, us, extra = self.solve(k, pd)
        if us is not None and pd.active.any():
            res, val = pd.nonlinear_cbf(
                us, self.cfg.dt, scene.vehicle.wheelbase, self.barrier.gamma
            )
            if res[pd.active][:, 0].min() < -self.cfg.cbf_tol:
                status, us = "nonlinear_cbf_violated", None
            else:
                stop = pd.par[:, 4] == STOP
                for key, mask in (("min_b", pd.active & ~stop), ("min_stop", pd.active & stop)):
                    if mask.any():
                        extra[key] = float(val[mask].min())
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


class RobustMpcCbf(MpcCbfBase):
    """QP-based robust MPC-CBF-CLF: OSQP (fixed sparsity, warm-started SQP) or, with
    ``MpcConfig(solver="daqp")``, the same QP condensed and solved by DAQP."""

    name = "robust_mpc"

    def __init__(
        self,
        vehicle: VehicleConfig | None = None,
        cfg: MpcConfig | None = None,
        barrier: BarrierConfig | None = None,
    ) -> None:
        super().__init__(vehicle, cfg, barrier)
        self.solvers: list[QpSolver | DenseQpSolver] = []
        v = self.vehicle
        self.cst = np.array(
            QpConstants(
                dt=self.cfg.dt,
                wheelbase=v.wheelbase,
                gamma=self.barrier.gamma,
                a_min=v.a_min,
                a_max=v.a_max,
                steer_rate=v.steer_rate_max,
                heading_alpha=self.heading_limit(),
            )
        )
        self.w = QpSolver.weights(self.cfg, v)

    def reset(self, n_agents: int, seed: int | None = None) -> None:
        """Fresh OSQP workspaces: a warm start (primal, dual, rho) carried over from another
        episode would make an episode depend on what was played before it."""
        super().reset(n_agents, seed)
        kind = DenseQpSolver if self.cfg.solver == "daqp" else QpSolver
        self.solvers = [kind(self.cfg.horizon, self.slots(), self.cfg) for _ in range(n_agents)]

    def solve(self, k: int, pd: ProblemData):
        if self.covered(pd):
            return "barrier_violated", None, {}
        qp = self.solvers[k]
        qp.warm(pd)
        status, extra = "unsolved", {}
        for _ in range(self.cfg.sqp_iters):
            qp.load(pd, self.cst, self.w)
            tol = qp.residual_tol()
            status, ok, z, resid = qp.solve()
            if not ok:
                return status, None, extra
            if resid > tol:
                return "linear_residual", None, extra
            xs, us = qp.split(z)
            extra = {"active": qp.active_cbf(z)}
            pd.ubar = us.copy()
            pd.xbar = rollout(pd.x0, us, self.cfg.dt, self.vehicle.wheelbase)
        return status, us.copy(), extra
