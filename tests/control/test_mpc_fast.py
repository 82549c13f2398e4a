"""The fast paths of the QP MPC-CBF give what the plain computations give."""

from __future__ import annotations

import numpy as np
from scipy import sparse

from safe_rmm.control.barrier_config import LANE_FRONT, LANE_REAR
from safe_rmm.control.mpc import RobustMpcCbf
from safe_rmm.control.mpc_bicycle import rollout
from safe_rmm.control.mpc_model import MpcConfig, prepare
from safe_rmm.control.mpc_nominal import speed_profile
from safe_rmm.control.mpc_qp import QpSolver, a_times, max_violation
from safe_rmm.sim.dynamics import VehicleConfig
from tests.control.conftest import ClosedLoop, highway_road

VC = VehicleConfig()


def _lane_change_scenes(ticks: int = 40):
    """Scenes of a CAV changing lanes beside and behind other vehicles, and its selections."""
    from safe_rmm.control.base import Reference

    loop = ClosedLoop(
        highway_road(),
        (1, 30.0, 12.0),
        [(0, 26.0, 12.0, "idm"), (0, 45.0, 9.0, "idm"), (1, 52.0, 8.0, "idm")],
    )
    lane_w = loop.road.lanes[0].width
    loop.world.set_lane(0, 0)  # the planner re-targets the lane at once (d = +lane_w)
    ctrl = RobustMpcCbf()
    ctrl.reset(1)
    out = []
    for t in range(ticks):
        scene = loop.scene()
        scene.refs = [Reference(0, 3.924, 20.0, d0=lane_w, s0=float(scene.ego_s[0]), length=40.0)]
        if t % 4 == 0:
            out.append((ctrl, scene, ctrl.selections(scene)[0]))
        loop.world.step(ctrl.control(scene)[0].u[None], 0.05)
    return out


def test_prepared_b0_is_the_worst_case_barrier_now():
    """The target-lane check reads ``ProblemData.b0``: it must be ``Selection.worst_values``."""
    seen = 0
    cases = set()
    for ctrl, scene, sel in _lane_change_scenes():
        if not sel.neighbours:
            continue
        pd = prepare(
            scene.ego[0],
            scene.refs[0],
            sel,
            ctrl.nominal(0, scene, scene.refs[0]),
            scene.road,
            ctrl.cfg,
            ctrl.barrier,
            VC,
            ctrl.slots(),
        )
        ref = sel.worst_values(
            np.asarray(scene.ego[0, :4], float), ctrl.barrier.epsilon, ctrl.barrier.mode
        )
        np.testing.assert_allclose(pd.b0[: len(ref)], ref, rtol=1e-12, atol=1e-12)
        seen += 1
        cases |= {nb.case for nb in sel.neighbours}
    assert seen >= 5 and {LANE_FRONT, LANE_REAR} <= cases


def test_residual_is_the_sparse_product():
    loop = ClosedLoop(highway_road(), (1, 20.0, 12.0), [(1, 70.0, 10.0, "idm")])
    ctrl = RobustMpcCbf(cfg=MpcConfig(solver="osqp"))  # the sparse form's CSC data
    ctrl.reset(1)
    scene = loop.scene()
    pd = prepare(
        scene.ego[0],
        scene.refs[0],
        ctrl.selections(scene)[0],
        ctrl.nominal(0, scene, scene.refs[0]),
        scene.road,
        ctrl.cfg,
        ctrl.barrier,
        VC,
        ctrl.slots(),
    )
    qp = ctrl.solvers[0]
    qp.warm(pd)
    qp.load(pd, ctrl.cst, ctrl.w)
    status, ok, z, resid = qp.solve()
    assert ok, status
    a = sparse.csc_matrix((qp.ax, (qp.a_rows, qp.a_cols)), shape=(qp.nr, qp.nv))
    az = a @ z
    assert resid == np.max(np.maximum(qp.lo - az, az - qp.hi))
    out = np.empty(qp.nr)
    a_times(qp.ax, qp.a_rows, qp.a_cols, z, out)
    np.testing.assert_allclose(out, az, rtol=1e-12, atol=1e-12)
    assert resid <= qp.residual_tol()
    assert max_violation(np.zeros(2), np.array([-1.0, 0.5]), np.array([1.0, 2.0])) == 0.5


def test_nominal_is_clipped_physical_and_bounds_the_steering():
    """prepare() keeps the nominal inside the acceleration bounds and never reversing."""
    ctrl = RobustMpcCbf(cfg=MpcConfig(horizon=10))
    loop = ClosedLoop(highway_road(), (1, 20.0, 2.0), [])
    ctrl.reset(1)
    scene = loop.scene()
    sel = ctrl.selections(scene)[0]
    ubar = np.column_stack([np.full(10, -20.0), np.full(10, 0.3)])
    pd = prepare(
        scene.ego[0], scene.refs[0], sel, ubar, scene.road, ctrl.cfg, ctrl.barrier, VC, ctrl.slots()
    )
    assert (pd.ubar[:, 0] >= VC.a_min).all() and (pd.ubar[:, 0] <= VC.a_max).all()
    assert pd.xbar[:, 3].min() >= -1e-12
    np.testing.assert_allclose(pd.xbar, rollout(pd.x0, pd.ubar, ctrl.cfg.dt, VC.wheelbase))
    expect = np.minimum(
        VC.steer_max, ctrl.cfg.lat_accel_max * VC.wheelbase / np.maximum(pd.xbar[:10, 3], 1.0) ** 2
    )
    np.testing.assert_allclose(pd.phimax, expect)
    v, a = speed_profile(2.0, scene.refs[0].v_ref, 10, 0.1, 3.0, 3.0)
    assert v[0] == 2.0 and np.all(np.diff(v) > 0)
    np.testing.assert_allclose(a, np.diff(v) / 0.1)


def test_solver_weights_and_fresh_workspaces():
    ctrl = RobustMpcCbf(cfg=MpcConfig(solver="osqp"))
    ctrl.reset(2)
    first = ctrl.solvers
    ctrl.reset(2)
    assert all(a is not b for a, b in zip(first, ctrl.solvers, strict=True))
    assert first[0].a_rows is ctrl.solvers[0].a_rows  # the pattern is built once per size
    assert QpSolver.weights(ctrl.cfg, VC).shape == (12,)
