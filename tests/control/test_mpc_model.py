"""control/mpc_model.py on problems the default controller met in closed loop
(tests/control/conftest.recorded_solves): a plan's nonlinear DT-CBF check (ProblemData.plan_check)
against the same quantities formed with numpy from the barrier along the rolled-out plan, and the
one-call ``freeze`` of a tick's problem against its kernels called one by one."""

from __future__ import annotations

import numpy as np
import pytest

from safe_rmm.control.barrier_config import STOP
from safe_rmm.control.mpc import RobustMpcCbf
from safe_rmm.control.mpc_bicycle import rollout
from safe_rmm.control.mpc_model import MpcConfig
from safe_rmm.control.mpc_nominal import nominal, speed_profile, stage_refs
from safe_rmm.control.mpc_slots import cbf_values, fill_slots
from safe_rmm.control.select_kernels import frame_intervals
from tests.control.conftest import recorded_solves

DT, WB, GAMMA = 0.1, 2.7, 0.25


def _reference(pd, us):
    """(smallest first-stage residual, smallest ellipse barrier, smallest stopping barrier)."""
    val, _ = cbf_values(rollout(pd.x0, us, DT, WB), pd.cth, pd.sth, pd.iv, pd.par)
    res = val[:, 1:] - (1 - GAMMA) * val[:, :-1] - GAMMA * pd.shift[:, None]
    stop = pd.par[:, 4] == STOP
    out = [res[pd.active, 0].min()]
    for mask in (pd.active & ~stop, pd.active & stop):
        out.append(val[mask].min() if mask.any() else np.inf)
    return tuple(out)


@pytest.mark.parametrize("scenario", ["intersection", "highway"])
def test_plan_check_is_the_barrier_along_the_plan(scenario):
    rng = np.random.default_rng(3)
    problems = [pd for pd, _ in recorded_solves(RobustMpcCbf(cfg=MpcConfig()), scenario, 5)]
    seen = np.zeros(3, dtype=int)  # an ellipse slot, a stopping slot, a violated first stage
    for n, pd in enumerate(problems[::3]):
        if not pd.active.any():
            continue
        us = pd.ubar + rng.normal(0.0, (0.0, 0.3, 3.0)[n % 3], pd.ubar.shape)
        got = pd.plan_check(us, DT, WB, GAMMA)
        assert tuple(got) == _reference(pd, us)
        seen += (got.min_b < np.inf, got.min_stop < np.inf, got.residual < -0.02)
    assert seen.min() > 0, seen  # every kind was compared


def _composed(ego, ref, sel, ubar, road, ctrl, vehicle):
    """One tick's problem arrays formed kernel by kernel (nominal, references, speed profile,
    each neighbour's intervals with its own ``no_reverse``, slots, the barrier now)."""
    cfg, bcfg, n = ctrl.cfg, ctrl.barrier, ctrl.cfg.horizon
    x0, ub = np.array([0.0, 0.0, ego[2], ego[3]]), ubar.copy()
    xbar, phimax = nominal(
        x0, ub, cfg.dt, vehicle.wheelbase, vehicle.a_min, vehicle.a_max, cfg.lat_accel_max,
        vehicle.steer_max,
    )  # fmt: skip
    lane = road.lanes[ref.lane]
    geo = (road.pts, road.cum, road.offsets, lane.points, lane.cum_s)
    refs = stage_refs(xbar, ego[0], ego[1], ref.lane, ref.d0, ref.s0, ref.length, *geo)
    a_ref = vehicle.a_max if sel.hurry else ref.a_ref
    vref, aref = speed_profile(ego[3], ref.v_ref, n, cfg.dt, a_ref, cfg.decel_ref)
    nbs = sel.neighbours[: bcfg.max_neighbours]
    times, eps = np.arange(n + 1) * cfg.dt, np.asarray(bcfg.epsilon, dtype=float)
    frame = (sel.theta, sel.origin[0], sel.origin[1], sel.contact)
    iv_nb = np.empty((len(nbs), n + 1, 4))
    for j, nb in enumerate(nbs):
        one = (nb.z[None, :4], np.array([nb.case]), np.array([nb.exact]))
        reverse = bcfg.no_reverse and nb.forward
        iv_nb[j] = frame_intervals(*one, *frame[:3], times, eps, frame[3], reverse)[0]
    par_nb = np.array([[nb.params.a, nb.params.b, nb.params.v0, nb.fixed_speed] for nb in nbs])
    cases = np.array([nb.case for nb in nbs], dtype=np.int64)
    stop = (bcfg.stop_lag, min(bcfg.stop_decel, -vehicle.a_min))
    stop_par = np.array([*stop, vehicle.length + bcfg.stop_margin, -1.0, float(STOP)])
    slots = (par_nb.reshape(-1, 4), cases, ctrl.slots(), n + 1, float(bcfg.mode), stop_par)
    iv, par, active = fill_slots(iv_nb, *slots, cfg.dt, -vehicle.a_min)
    b0, _ = cbf_values(x0[None, :], np.cos(sel.theta), np.sin(sel.theta), iv[:, :1], par)
    return dict(
        x0=x0, ubar=ub, xbar=xbar, phimax=phimax, refs=refs, vref=vref, aref=aref, iv=iv,
        par=par, active=active, b0=b0[:, 0], shift=np.minimum(b0[:, 0], 0.0),
    )  # fmt: skip


@pytest.mark.parametrize("scenario", ["intersection", "highway"])
def test_the_frozen_problem_is_its_kernels_one_by_one(scenario):
    """``freeze`` (one compiled call) gives bit for bit what its parts give called one by one,
    on every problem of a closed-loop episode (neighbours kept from reversing or not)."""
    ctrl = RobustMpcCbf(cfg=MpcConfig())
    inner, forwards = ctrl.problem, []

    def problem(k, scene, ref, sel):
        ubar, pd = ctrl.nominal(k, scene, ref), inner(k, scene, ref, sel)
        want = _composed(scene.ego[k], ref, sel, ubar, scene.road, ctrl, scene.vehicle)
        for name, value in want.items():  # before the solver moves the plan on
            np.testing.assert_array_equal(getattr(pd, name), value, err_msg=name)
        forwards.append([nb.forward for nb in sel.neighbours[: ctrl.barrier.max_neighbours]])
        return pd

    ctrl.problem = problem
    recorded_solves(ctrl, scenario, 4)
    kinds = {f for fw in forwards for f in fw}
    assert len(forwards) > 100 and True in kinds, (len(forwards), kinds)
