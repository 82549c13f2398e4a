"""An oncoming vehicle that looks possibly along (:func:`safe_rmm.control.neighbours.select`):
``no_reverse`` holds only for a vehicle whose reported lanes run the ego's way.

Found by issue 18's ``adv_ctrl`` adversary (intersection, episode seeds 889305683 and
3740186106): a CAV turning left yields to the priority CAV coming straight from the opposite
arm and stands short of the conflict zone, where the two lanes run 2.65-3.5 m apart. Near it,
the velocity error makes the oncoming CAV look possibly along the ego lane, so its box reaches
the ego's corridor and it is a case-i (preceding) vehicle; clipping its along-lane speed at 0
(``no_reverse``) hid its approach, the yielder crept forward and was hit.
"""

import numpy as np
from conftest import intersection_road

from safe_rmm.control import neighbours
from safe_rmm.control.barrier_config import CROSSING, PRECEDING, BarrierConfig
from safe_rmm.control.mpc import RobustMpcCbf
from safe_rmm.control.neighbours import select
from safe_rmm.control.road_conflicts import lane_conflicts
from safe_rmm.control.selection_inputs import EgoView, Seen, SelectContext
from safe_rmm.sim.dynamics import VehicleConfig
from safe_rmm.sim.world import CAV

ROAD, INDEX = intersection_road()
EGO, ONCOMING = INDEX[("S", 0, "left")], INDEX[("N", 0, "straight")]
BC, VC = BarrierConfig(), VehicleConfig()
CLR = 0.5 * (BC.length + BC.width) + BC.clearance
S_E, S_O = next((s_e, s_o) for o, s_e, s_o, _ in lane_conflicts(ROAD, EGO) if o == ONCOMING)
EPS = BC.epsilon[0]


def adv_error(truth: np.ndarray) -> np.ndarray:
    """adv_ctrl's error (n, 4) seen from vehicle 0: the box vertex farthest from it."""
    sign = np.sign(truth[:, :2] - truth[0, :2])
    sign[sign == 0.0] = 1.0
    return EPS * np.concatenate([sign, sign], axis=1)


def _standing_yielder(s_oncoming: float, reported: bool):
    """The found episode at 4.95 s: the ego (world index 1, standing at s = 84.53 m on the
    left turn) and the priority CAV 0 at 8.4 m/s on the opposite straight lane."""
    pe, he = ROAD.lanes[EGO].position(84.53), float(ROAD.lanes[EGO].heading(84.53))
    lane = ROAD.lanes[ONCOMING]
    po, ho = lane.position(s_oncoming), float(lane.heading(s_oncoming))
    truth = np.array([[*pe, 0.0, 0.0], [*po, 8.4 * np.cos(ho), 8.4 * np.sin(ho)]])
    others = (truth + adv_error(truth))[::-1]  # world order: CAV 0 oncoming, CAV 1 the ego
    others[1] = truth[0]
    reports = None
    if reported:
        reports = np.zeros((2, len(ROAD.lanes)))
        reports[0, ONCOMING] = reports[1, EGO] = 0.5
    ego = np.r_[pe, he, 0.0, 0.0, 0.0]
    return select(
        EgoView(ego, 1, EGO, 84.53, 0.0, False),
        Seen(others, np.array([CAV, CAV]), {}, reports),
        SelectContext(ROAD, BC, VC),
    )


def test_the_oncoming_vehicle_keeps_its_approach_in_the_prediction():
    far = _standing_yielder(86.0, True)
    assert [(nb.index, nb.case, nb.forward) for nb in far.neighbours] == [(0, CROSSING, True)]
    for s in (88.0, 90.0, 92.0):
        sel = _standing_yielder(s, True)
        assert [(nb.index, nb.case, nb.forward) for nb in sel.neighbours] == [(0, PRECEDING, False)]
        lo = sel.intervals(np.array([0.0, 1.0]), BC.epsilon)[0, :, 0]
        assert lo[1] < lo[0] - 7.0  # it may approach at its perceived speed plus the error


def test_negative_control_without_a_report_no_reverse_hides_the_approach():
    for s in (88.0, 90.0, 92.0):
        sel = _standing_yielder(s, False)
        assert [(nb.index, nb.case, nb.forward) for nb in sel.neighbours] == [(0, PRECEDING, True)]
        lo = sel.intervals(np.array([0.0, 1.0]), BC.epsilon)[0, :, 0]
        assert lo[1] == lo[0]


def _yielder_meets_oncoming(closed_loop):
    """Closed loop: the ego standing 2 m short of the zone, an oncoming runner 15 m before
    it at 8 m/s, the ego perceiving it with the adv_ctrl error."""
    loop = closed_loop(
        ROAD,
        (EGO, S_E - CLR - 2.0, 0.0),
        [(ONCOMING, S_O - CLR - 15.0, 8.0, "runner")],
        error=lambda t, truth: adv_error(truth),
    )
    return loop.run(RobustMpcCbf(VC), 5.0)


def test_the_yielder_stands_while_the_oncoming_runner_passes(closed_loop):
    assert _yielder_meets_oncoming(closed_loop)["collisions"] == []


def test_negative_control_no_reverse_for_every_vehicle_collides(closed_loop, monkeypatch):
    monkeypatch.setattr(neighbours, "_reported_forward", lambda *a: True)
    out = _yielder_meets_oncoming(closed_loop)
    assert [(c.i, c.j) for c in out["collisions"]] == [(0, 1)]
