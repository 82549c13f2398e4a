"""MPC-CBF controllers: status handling, QP vs IPOPT, closed loop (the QP's values against its
pattern: test_mpc_fill.py)."""

from __future__ import annotations

import pytest

import safe_rmm
from safe_rmm.control.barrier_config import BarrierConfig
from safe_rmm.control.mpc import RobustMpcCbf
from safe_rmm.control.mpc_model import MpcConfig, prepare
from safe_rmm.control.mpc_qp import QpSolver
from safe_rmm.control.nmpc import NonlinearMpcCbf
from safe_rmm.sim.dynamics import VehicleConfig
from tests.control.conftest import ClosedLoop, highway_road, intersection_road
from tests.control.test_mpc_base import INFO_KEYS

VC = VehicleConfig()


@pytest.mark.parametrize(
    "limits",
    [
        {"solver": "osqp", "osqp_max_iter": 10, "osqp_eps": 1e-9},
        {"solver": "daqp", "daqp_iter_limit": 2},
    ],
)
def test_iteration_limit_counts_as_failure(limits):
    ctrl = RobustMpcCbf(cfg=MpcConfig(**limits))
    loop = ClosedLoop(highway_road(), (1, 20.0, 12.0), [(1, 45.0, 6.0, "idm")])
    res = ctrl.control(loop.scene())[0]
    assert res.fallback and res.status == "maximum iterations reached"


def test_ipopt_iteration_limit_counts_as_failure():
    ctrl = NonlinearMpcCbf(cfg=MpcConfig(ipopt_max_iter=5))
    loop = ClosedLoop(highway_road(), (1, 20.0, 12.0), [(1, 45.0, 6.0, "idm")])
    res = ctrl.control(loop.scene())[0]
    assert res.fallback and res.status == "Maximum_Iterations_Exceeded"


def _cross_check_states():
    """~20 prepared problems from closed-loop highway and intersection runs."""
    out = []
    for gap, v in [(18.0, 12.0), (25.0, 12.0), (35.0, 14.0), (45.0, 10.0)]:
        loop = ClosedLoop(highway_road(), (1, 20.0, v), [(1, 20.0 + gap, 6.0, "stop_go")])
        out += _record(loop, RobustMpcCbf(), ticks=(0, 10, 20, 30))
    road, _ = intersection_road()
    names = {ln.name: ln.id for ln in road.lanes}
    loop = ClosedLoop(
        road,
        (names["S0-straight"], 45.0, 8.0),
        [(names["E0-straight"], 60.0, 10.0, "runner")],
        v_ref=15.0,
    )
    out += _record(loop, RobustMpcCbf(), ticks=(0, 10, 20, 30))
    return out


def _record(loop, ctrl, ticks):
    ctrl.reset(1)
    out = []
    for t in range(max(ticks) + 1):
        scene = loop.scene()
        if t in ticks:
            sel = ctrl.selections(scene)[0]
            out.append(
                prepare(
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
            )
        res = ctrl.control(scene)[0]
        loop.world.step(res.u[None], 0.05)
    return out


def test_qp_and_ipopt_agree_on_the_first_control():
    """SQP on the QP (5 iterations) and IPOPT solve the same NLP: where both succeed the first
    control agrees within 0.05 m/s^2 and 0.01 rad (observed: <= 2e-3 m/s^2); they succeed on
    the same states but for at most two (IPOPT's iteration limit near infeasibility)."""
    qp = RobustMpcCbf(cfg=MpcConfig(sqp_iters=5, osqp_eps=1e-6, osqp_max_iter=20000))
    nlp = NonlinearMpcCbf()
    qp.reset(1)
    agree = differ = 0
    for pd in _cross_check_states():
        _, uq, _ = qp.solve(0, prepare_copy(pd))
        _, un, _ = nlp.solve(0, prepare_copy(pd))
        if (uq is None) != (un is None):
            differ += 1
            continue
        if uq is None:
            continue
        assert uq[0, 0] == pytest.approx(un[0, 0], abs=0.05)
        assert uq[0, 1] == pytest.approx(un[0, 1], abs=0.01)
        agree += 1
    assert agree >= 12 and differ <= 2


def prepare_copy(pd):
    from copy import deepcopy

    return deepcopy(pd)


def test_closed_loop_behind_a_hard_braking_vehicle_keeps_the_barrier():
    loop = ClosedLoop(highway_road(), (1, 20.0, 14.0), [(1, 50.0, 8.0, "stop_go")])
    out = loop.run(RobustMpcCbf(), 8.0, BarrierConfig())
    assert out["collisions"] == []
    assert out["min_true_b"] >= 0.0
    assert loop.world.state[0, 3] < 8.0  # it really slowed down


def test_qp_weights_shape():
    assert QpSolver.weights(MpcConfig(), VC).shape == (12,)


def test_whole_episode_in_the_environment():
    env = safe_rmm.make_env("highway", controller=RobustMpcCbf(), seed=3)
    env.reset(seed=3)
    infos = {}
    for _ in range(3):
        _, _, _, _, infos = env.step({a: 0 for a in env.agents})
    assert all(INFO_KEYS <= set(i["controller"]) for i in infos.values())


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["highway", "intersection"])
def test_episodes_without_cav_collisions(scenario):
    env = safe_rmm.make_env(scenario, controller=RobustMpcCbf(), noise="rand", seed=0)
    for seed in range(3):
        env.reset(seed=seed)
        while env.agents:
            env.step({a: 0 for a in env.agents})
        cav = set(env.world.cav_idx.tolist())
        assert not [c for c in env.world.collisions if c.i in cav or c.j in cav]
