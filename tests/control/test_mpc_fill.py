"""The QP of one linearisation (control.mpc_fill): inside the fixed pattern, its equality rows,
the equilibrated CBF rows and the free rows of unused slots."""

from __future__ import annotations

import numpy as np
import pytest

from safe_rmm.control.mpc import RobustMpcCbf
from safe_rmm.control.mpc_fill import CBF_ROW_NORM, INF, fill_problem
from safe_rmm.control.mpc_layout import N_STATE, cbf_row, pattern, qp_layout, sizes
from safe_rmm.control.mpc_model import MpcConfig, prepare
from safe_rmm.sim.dynamics import VehicleConfig
from tests.control.conftest import ClosedLoop, highway_road

VC = VehicleConfig()


def _following_problem(gap=25.0, v=12.0, mpc=None, horizon=10):
    """A prepared problem: CAV behind a slower vehicle on the highway (world index 1)."""
    loop = ClosedLoop(highway_road(), (1, 20.0, v), [(1, 20.0 + gap, 6.0, "idm")])
    ctrl = mpc or RobustMpcCbf(cfg=MpcConfig(horizon=horizon))
    ctrl.reset(1)
    scene = loop.scene()
    sel = ctrl.selections(scene)[0]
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
    return ctrl, scene, pd


def test_filled_matrices_stay_inside_the_fixed_pattern():
    ctrl, _, pd = _following_problem()
    qp = ctrl.solvers[0]
    qp.load(pd, ctrl.cst, ctrl.w)
    a_ent, p_ent = pattern(10, ctrl.slots())
    mask = np.zeros_like(qp.d_a, dtype=bool)
    mask[tuple(np.array(a_ent).T)] = True
    assert not np.any(qp.d_a[~mask])
    pm = np.zeros_like(qp.d_p, dtype=bool)
    pm[tuple(np.array(p_ent).T)] = True
    assert not np.any(qp.d_p[~pm])
    assert (qp.nv, qp.nr) == sizes(10, ctrl.slots())


def test_initial_state_rows_pin_the_relative_state():
    ctrl, _, pd = _following_problem()
    qp = ctrl.solvers[0]
    fill_problem(qp, pd, ctrl.cst, ctrl.w)
    np.testing.assert_array_equal(qp.d_a[:N_STATE, :N_STATE], np.eye(N_STATE))
    assert not np.any(qp.d_a[:N_STATE, N_STATE:])
    np.testing.assert_array_equal(qp.lo[:N_STATE], pd.x0)
    np.testing.assert_array_equal(qp.hi[:N_STATE], pd.x0)


def test_cbf_rows_are_equilibrated_and_unused_slots_are_free():
    """An active slot's rows have their largest coefficient at CBF_ROW_NORM and a finite lower
    bound only; an unused slot's rows are empty with infinite bounds."""
    ctrl, _, pd = _following_problem()
    qp = ctrl.solvers[0]
    fill_problem(qp, pd, ctrl.cst, ctrl.w)
    lay = qp_layout(qp.n, qp.m)
    active = np.flatnonzero(pd.active)
    unused = np.flatnonzero(~pd.active.astype(bool))
    assert len(active) >= 1 and len(unused) >= 1  # both kinds are checked
    for j in active:
        for k in range(qp.n):
            r = cbf_row(lay, j, k)
            assert np.abs(qp.d_a[r]).max() == pytest.approx(CBF_ROW_NORM, rel=1e-12)
            assert -INF < qp.lo[r] < INF and qp.hi[r] == INF
    for j in unused:
        for k in range(qp.n):
            r = cbf_row(lay, j, k)
            assert not np.any(qp.d_a[r])
            assert (qp.lo[r], qp.hi[r]) == (-INF, INF)
