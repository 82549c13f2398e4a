"""The MPC's heading bound: the plan keeps |psi - lane heading| below the barrier's
``ego_heading_max`` (less ``MpcConfig.heading_margin``), the assumption that makes ``b >= 0``
exclude overlap, and the truth model stays inside ``ego_heading_max``."""

from __future__ import annotations

import numpy as np
import pytest

import safe_rmm
from safe_rmm.config import ConfigError
from safe_rmm.control.barrier_config import BarrierConfig
from safe_rmm.control.base import Reference
from safe_rmm.control.mpc import RobustMpcCbf
from safe_rmm.control.mpc_bicycle import rollout
from safe_rmm.control.mpc_fill import heading_bound, wrap
from safe_rmm.control.mpc_model import MpcConfig, prepare
from safe_rmm.control.nmpc import NonlinearMpcCbf
from safe_rmm.control.registry import make_controller
from safe_rmm.settings import load_config
from safe_rmm.sim.dynamics import VehicleConfig
from tests.control.conftest import ClosedLoop, highway_road

ALPHA = BarrierConfig().ego_heading_max
LIMIT = ALPHA - MpcConfig().heading_margin


def _refs(h: float) -> np.ndarray:
    """(2, 6) stage references whose lane heading is ``h`` (the normal is (-sin h, cos h))."""
    refs = np.zeros((2, 6))
    refs[:, 2], refs[:, 3] = -np.sin(h), np.cos(h)
    return refs


def test_bound_is_centred_on_the_lane_heading_unwrapped_next_to_the_plan():
    h = np.pi - 0.05
    lo, hi = heading_bound(_refs(h), -np.pi + 0.1, 1, 0.3, 0.0)  # the plan is across +-pi
    assert (lo + hi) / 2 == pytest.approx(-np.pi - 0.05)
    assert hi - lo == pytest.approx(0.6)
    lo, hi = heading_bound(_refs(0.2), 0.2, 1, 0.3, 0.5)  # already 0.5 off: may keep it
    assert (lo, hi) == pytest.approx((-0.3, 0.7))
    assert heading_bound(_refs(0.2), 0.2, 1, -1.0, 0.0) == (-1e30, 1e30)


def _sharp_change(mpc: MpcConfig, controller=RobustMpcCbf):
    """A CAV at 8 m/s in lane 1 asked to reach lane 2's centre within 6 m (path slope ~0.8 rad,
    twice what the ellipses assume): (loop, controller)."""
    road = highway_road()
    loop = ClosedLoop(road, (1, 30.0, 8.0), [], v_ref=8.0, a_ref=0.0)
    target = road.lanes[1].left if road.lanes[1].left >= 0 else road.lanes[1].right
    s, d = road.lanes[target].to_frenet(loop.world.state[:1, :2])
    loop.ref = Reference(target, 0.0, 8.0, float(d[0]), float(s[0]), 6.0)
    return loop, controller(VehicleConfig(), mpc, BarrierConfig())


@pytest.mark.parametrize(
    "controller,solver", [(RobustMpcCbf, "osqp"), (RobustMpcCbf, "daqp"), (NonlinearMpcCbf, "osqp")]
)
def test_the_plan_keeps_the_heading_below_the_limit(controller, solver):
    """The first plan of a sharp change stays within the limit (the QP's own, linearised
    states, solved tightly; their nonlinear rollout within the margin); without the bound the
    same problem's plan goes past ``ego_heading_max`` (the bound is what holds it)."""
    worst = {}
    for bound in (True, False):
        tight = {
            "osqp_eps": 1e-6,
            "osqp_max_iter": 20000,  # the QP to its constraints' accuracy
            "solver": solver,
        }
        loop, ctrl = _sharp_change(MpcConfig(heading_bound=bound, **tight), controller)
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
            scene.vehicle,
            ctrl.slots(),
        )
        status, us, _ = ctrl.solve(0, pd)
        assert us is not None, status
        h = np.arctan2(-pd.refs[:, 2], pd.refs[:, 3])  # a straight lane: one heading
        xs = rollout(pd.x0, us, ctrl.cfg.dt, scene.vehicle.wheelbase)
        worst[bound] = float(np.abs(wrap(xs[1:, 2] - h[1:])).max())
        if controller is RobustMpcCbf and bound:
            qp = ctrl.solvers[0]
            planned = qp.split(qp.solution())[0]
            assert np.abs(wrap(planned[1:, 2] - h[1:])).max() <= LIMIT + 1e-3
    assert worst[True] <= (LIMIT + 1e-3 if controller is NonlinearMpcCbf else ALPHA)
    assert worst[False] > ALPHA


def test_the_true_heading_stays_inside_what_the_ellipses_assume():
    """Closed loop against the truth model (actuator lag): the sharp change is flown within
    ``ego_heading_max`` and still completes; without the bound it is not."""
    worst, final_d = {}, {}
    for bound in (True, False):
        loop, ctrl = _sharp_change(MpcConfig(heading_bound=bound))
        ctrl.reset(1)
        w, err = loop.world, 0.0
        for _ in range(60):  # 3 s
            res = ctrl.control(loop.scene())[0]
            w.step(res.u[None], 0.05)
            lane = w.road.lanes[loop.ref.lane]
            s, d = lane.to_frenet(w.state[:1, :2])
            err = max(err, abs(float(wrap(w.state[0, 2] - lane.heading(s)[0]))))
        worst[bound], final_d[bound] = err, abs(float(d[0]))
    assert worst[True] <= ALPHA
    assert worst[False] > ALPHA
    assert final_d[True] < 0.3  # it got there


def test_random_play_at_the_intersection_keeps_the_heading():
    """Random masked actions (lane changes that time out under way included, seed 3) under
    the robust MPC: every CAV's true heading stays within ``ego_heading_max`` of its lane."""
    plain = safe_rmm.make_env("intersection")
    env = safe_rmm.make_env("intersection", controller=make_controller("robust_mpc", plain.cfg))
    worst = 0.0
    for seed in (1, 2, 3):
        obs, _ = env.reset(seed=seed)
        rng, w = np.random.default_rng(seed), env.world
        while env.agents:
            obs, *_ = env.step(
                {a: int(rng.choice(np.flatnonzero(o["action_mask"]))) for a, o in obs.items()}
            )
            c = w.cav_idx
            worst = max(worst, float(np.abs(wrap(w.state[c, 2] - w.lane_heading[c])).max()))
    assert LIMIT - 0.05 < worst <= ALPHA  # the bound was reached, and held


def test_a_margin_above_the_assumed_heading_is_refused():
    with pytest.raises(ConfigError, match="mpc.heading_margin"):
        load_config("highway", sets=["mpc.heading_margin=0.5"])
    load_config("highway", sets=["mpc.heading_margin=0.5", "mpc.heading_bound=false"])
