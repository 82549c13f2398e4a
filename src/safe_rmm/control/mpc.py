"""Robust MPC with discrete-time CBF and soft CLFs, solved as QPs (paper IV-B).

Each tick, for every CAV: select the constrained neighbours from the perceived states
(:mod:`~safe_rmm.control.neighbours`), freeze the problem (:func:`~safe_rmm.control.mpc_model.
prepare`) around the previous plan shifted by one tick, then ``sqp_iters`` times linearise into
the QP of :mod:`~safe_rmm.control.mpc_fill` and solve it: condensed by DAQP
(:mod:`~safe_rmm.control.mpc_dense`, ``mpc.solver = daqp``, the default) or sparse by OSQP
(:mod:`~safe_rmm.control.mpc_qp`, the reference), one workspace per CAV. The plan keeps the
ego heading within ``BarrierConfig.ego_heading_max`` less ``MpcConfig.heading_margin`` of its
lane (the heading the ellipses' coverage assumes; without
the bound the QP could "escape" a barrier by steering out of its lane). A result counts only if
the solver reports a clean ``solved``, the linearised constraints hold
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

The neighbour selection and the decisions made on it (the action mask, the coordinated
intents) are in :mod:`~safe_rmm.control.mpc_selection`, the per-tick loop shared with the NLP
peer in :mod:`~safe_rmm.control.mpc_base`.

Construct as ``RobustMpcCbf(vehicle, MpcConfig(...), BarrierConfig(...))``;
``MpcConfig(robust=False)`` gives the non-robust ``mpc`` (epsilon = 0).
"""

from __future__ import annotations

import numpy as np

from safe_rmm.control.barrier_config import BarrierConfig
from safe_rmm.control.mpc_base import MpcCbfBase
from safe_rmm.control.mpc_bicycle import rollout
from safe_rmm.control.mpc_dense import DenseQpSolver
from safe_rmm.control.mpc_layout import QpConstants
from safe_rmm.control.mpc_model import MpcConfig, ProblemData
from safe_rmm.control.mpc_qp import QpSolver
from safe_rmm.sim.dynamics import VehicleConfig


class RobustMpcCbf(MpcCbfBase):
    """QP-based robust MPC-CBF-CLF: the QP condensed and solved by DAQP (the default) or, with
    ``MpcConfig(solver="osqp")``, sparse by OSQP (fixed sparsity, warm-started)."""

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
        """Fresh QP workspaces: a warm start (primal, dual, rho) carried over from another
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
