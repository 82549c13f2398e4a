"""The MPC-CBF per-tick loop (control/mpc_base.py): the braking fallback holds the lane at the
current offset, a held lane change keeps the offset, an infeasible problem falls back with the
full info record and the next tick is linearised around braking, and the heading bound is the
barrier's less the margin."""

from __future__ import annotations

import numpy as np
import pytest

from safe_rmm.control.barrier_config import BarrierConfig
from safe_rmm.control.base import Reference
from safe_rmm.control.mpc import RobustMpcCbf
from safe_rmm.control.mpc_base import fallback_command, held_reference
from safe_rmm.control.mpc_model import MpcConfig
from safe_rmm.sim.dynamics import VehicleConfig
from tests.control.conftest import ClosedLoop, highway_road

VC = VehicleConfig()
INFO_KEYS = {
    "status",
    "fallback",
    "solve_time",
    "active_constraints",
    "min_predicted_b",
    "min_predicted_stop",
    "n_constrained",
}


def test_infeasible_problem_falls_back_to_full_braking():
    ctrl = RobustMpcCbf()
    loop = ClosedLoop(highway_road(), (1, 20.0, 15.0), [(1, 29.0, 0.0, "idm")])
    res = ctrl.control(loop.scene())[0]
    assert res.fallback and res.status != "solved"
    assert res.u[0] == VC.a_min
    assert set(res.info) == INFO_KEYS and res.info["fallback"]
    assert np.isnan(res.info["min_predicted_b"]) and res.info["n_constrained"] >= 1
    assert np.array_equal(ctrl.plans[0], np.tile(res.u, (ctrl.cfg.horizon, 1)))  # next nominal


def test_an_accepted_plan_is_applied_and_kept():
    ctrl = RobustMpcCbf()
    loop = ClosedLoop(highway_road(), (1, 20.0, 12.0), [(1, 60.0, 12.0, "idm")])
    res = ctrl.control(loop.scene())[0]
    assert not res.fallback and res.status == "solved"
    assert np.array_equal(res.u, ctrl.plans[0][0]) and ctrl.plans[0].shape == (10, 2)
    assert res.info["min_predicted_b"] >= 0.0


@pytest.mark.parametrize("offset", [0.0, 0.8, -0.8])
def test_the_braking_fallback_holds_the_lane_at_its_offset(offset):
    road = highway_road()
    loop = ClosedLoop(road, (1, 20.0, 10.0), [])
    lane = road.lanes[1]
    normal = np.array([-np.sin(lane.heading(20.0)), np.cos(lane.heading(20.0))])
    scene = loop.scene()
    scene.ego[0, :2] += offset * normal  # the CAV off the lane centre, parallel to it
    scene.ego_d[0] = offset
    a, phi = fallback_command(scene, 0)
    assert a == VC.a_min
    assert abs(phi) < 1e-6  # straight road, aimed along its own offset: no steering
    scene.ego[0, 2] += 0.1  # heading off the lane to the left: steer back right
    assert fallback_command(scene, 0)[1] < -1e-3
    scene.ego[0, 2] -= 0.2
    assert fallback_command(scene, 0)[1] > 1e-3
    if offset:  # the negative control: aimed at the centre line, it would steer
        scene.ego[0, 2] += 0.1
        scene.ego_d[0] = 0.0
        assert abs(fallback_command(scene, 0)[1]) > 1e-3


def test_a_held_change_keeps_the_offset_and_the_rest_of_the_reference():
    ref = Reference(2, 1.5, 18.0, d0=3.5, s0=40.0, length=30.0)
    held = held_reference(ref, 1.2)
    assert (held.lane, held.a_ref, held.v_ref) == (2, 1.5, 18.0)
    assert [held.d_ref(s) for s in (0.0, 40.0, 1e6)] == [1.2, 1.2, 1.2]


def test_the_heading_bound_is_the_barriers_less_the_margin():
    barrier = BarrierConfig()
    ctrl = RobustMpcCbf(cfg=MpcConfig(), barrier=barrier)
    assert ctrl.heading_limit() == barrier.ego_heading_max - MpcConfig().heading_margin
    assert RobustMpcCbf(cfg=MpcConfig(heading_bound=False)).heading_limit() == -1.0
    margin = barrier.ego_heading_max + 0.01
    with pytest.raises(ValueError, match="heading_margin"):
        RobustMpcCbf(cfg=MpcConfig(heading_margin=margin), barrier=barrier)
