"""Commitment at a crossing (:func:`safe_rmm.control.commitment.cross_ahead_ok`): a CAV that
can no longer stop before a conflict zone drops the crossing vehicle's constraint only if it
can clear the zone before that vehicle can enter it; otherwise the constraint stays.

Found by issue 18's ``adv_ctrl`` adversary (intersection, episode seed 742431198): CAV 2 had
committed at 8.8 m/s to the conflict with a red-light runner, was then held up by another
crossing HDV and crept at 0.7-0.9 m/s just short of the runner's zone, still "committed"; once
the other HDV had gone it hurried off from walking pace, blind to the runner, and was hit.
"""

import numpy as np
import pytest
from conftest import intersection_road

from safe_rmm.control import crossings
from safe_rmm.control.barrier_config import CROSSING, PRECEDING, BarrierConfig
from safe_rmm.control.commitment import clear_time, committed_lanes, cross_ahead_ok, stop_distance
from safe_rmm.control.mpc import RobustMpcCbf
from safe_rmm.control.neighbours import select
from safe_rmm.control.road_conflicts import lane_conflicts
from safe_rmm.control.selection_inputs import (
    Approach,
    EgoView,
    Seen,
    SelectContext,
    hurry_cap,
)
from safe_rmm.sim.dynamics import VehicleConfig
from safe_rmm.sim.world import CAV, HDV

ROAD, INDEX = intersection_road()
EGO, RUNNER = INDEX[("N", 1, "straight")], INDEX[("E", 0, "straight")]
BC, VC = BarrierConfig(), VehicleConfig()
CLR = 0.5 * (BC.length + BC.width) + BC.clearance
CONFLICT = next(c for c in lane_conflicts(ROAD, EGO) if c.other == RUNNER)
S_E, S_O = CONFLICT.s_e, CONFLICT.s_o


def test_clear_time_matches_a_fine_integration():
    for d, v, a, cap in [(8.8, 0.9, 2.0, 12.0), (20.0, 9.0, 2.0, 10.0), (3.0, 15.0, 2.0, 10.0)]:
        x, u, t = 0.0, min(v, cap), 0.0
        while x < d:
            u2 = min(u + a * 1e-4, cap)
            x, u, t = x + 0.5 * (u + u2) * 1e-4, u2, t + 1e-4
        assert clear_time(d, v, a, cap) == pytest.approx(t, abs=2e-4)
    assert clear_time(0.0, 5.0, 2.0, 10.0) == 0.0


def _selection(s_ego, v_ego, s_runner, v_runner=9.75, update=None):
    state = np.zeros((2, 4))
    for k, (ln, s, v) in enumerate([(EGO, s_ego, v_ego), (RUNNER, s_runner, v_runner)]):
        lane = ROAD.lanes[ln]
        h = float(lane.heading(s))
        state[k] = (*lane.position(s), h, v)
    others = np.c_[state[:, :2], state[:, 3:4] * np.c_[np.cos(state[:, 2]), np.sin(state[:, 2])]]
    bc = BC.model_copy(update={"epsilon": (0.0,) * 4, **(update or {})})
    sel = select(
        EgoView(np.r_[state[0], 0.0, 0.0], 0, EGO, s_ego, 0.0, False),
        Seen(others, np.array([CAV, HDV]), {}),
        SelectContext(ROAD, bc, VC),
    )
    return sel, committed_lanes(ROAD, EGO, s_ego, v_ego, bc, VC)


def _clears_ahead(s_ego, v_ego, s_runner, v_runner=9.75):
    """:func:`cross_ahead_ok` for the ego at (s_ego, v_ego) and the runner at s_runner."""
    ego = EgoView(np.array([0.0, 0.0, 0.0, v_ego]), 0, EGO, s_ego, 0.0, False)
    ctx = SelectContext(ROAD, BC, VC)
    return cross_ahead_ok(ego, ctx, CONFLICT, Approach(s_runner, v_runner))


def test_a_committed_crawler_keeps_the_runner_it_cannot_clear_ahead_of():
    # the found episode at 3.6 s: 0.4 m short of the zone at 0.9 m/s, runner 1.3 s from it
    s_ego, s_runner = S_E - CLR - 0.4, S_O - CLR - 12.6
    sel, mine = _selection(s_ego, 0.9, s_runner)
    assert RUNNER in mine  # committed (the margin): it may not stop, it may not blindly go
    assert not _clears_ahead(s_ego, 0.9, s_runner)
    assert [(nb.index, nb.case) for nb in sel.neighbours] == [(1, CROSSING)]
    assert not sel.hurry
    # the same commitment at speed, or with the runner far away, hurries through
    for v_ego, s_r in ((9.0, s_runner - 20.0), (0.9, s_runner - 45.0)):
        s_e = S_E - CLR - 0.2 - stop_distance(v_ego, VC)
        sel, mine = _selection(s_e, v_ego, s_r)
        assert RUNNER in mine
        assert _clears_ahead(s_e, v_ego, s_r)
        assert sel.neighbours == [] and sel.hurry


def test_an_ego_that_can_still_stop_goes_on_only_with_time_to_spare():
    """intersection, adv_ctrl, episode seed 15: CAV 1 went on towards two zones it could clear
    ahead of their HDVs with 0.024 s to spare, committed one tick later with 0.001 s, and its
    hurry from cruising lagged the model (actuator lag), so at the next tick it could no
    longer clear one of them: that HDV's constraint came back inside the block, slowed it, and
    the runner of the other zone hit it. Short of commitment the ego now stops before a zone
    it would clear with less than ``commit_spare`` to spare; with more, or with no spare
    asked (the negative control), it goes on, the runner a constraint until it commits."""
    v_ego = 8.0
    s_ego = S_E - CLR - stop_distance(v_ego, VC) - BC.commit_margin - 3.0  # not committed
    cap = hurry_cap(ROAD.lanes[EGO], s_ego, S_E + CLR, BC)
    t_clear = clear_time(S_E + CLR - s_ego, v_ego, BC.merge_accel, cap)

    def chosen(spare_left: float, spare: float):
        s_runner = S_O - CLR - 9.75 * (t_clear + spare_left)
        sel, mine = _selection(s_ego, v_ego, s_runner, update={"commit_spare": spare})
        assert RUNNER not in mine
        return sorted((nb.index, nb.case) for nb in sel.neighbours)

    stop = (-1, PRECEDING)  # the virtual stop before the zone
    assert BC.commit_spare == 0.2
    assert stop in chosen(0.1, 0.2) and (1, CROSSING) in chosen(0.1, 0.2)
    assert chosen(0.3, 0.2) == [(1, CROSSING)]
    assert chosen(0.1, 0.0) == [(1, CROSSING)]


def _crawler_meets_runner(closed_loop):
    """Closed loop from the found episode's state: robust MPC, exact perception."""
    loop = closed_loop(
        ROAD, (EGO, S_E - CLR - 0.4, 0.9), [(RUNNER, S_O - CLR - 12.6, 9.75, "runner")]
    )
    return loop.run(RobustMpcCbf(VC), 4.0)


def test_the_crawler_waits_for_the_runner(closed_loop):
    out = _crawler_meets_runner(closed_loop)
    assert out["collisions"] == []
    assert out["fallbacks"] > 0  # it stood on the fallback brake while the runner passed


def test_negative_control_the_blind_hurry_collides(closed_loop, monkeypatch):
    real = crossings.crossing_candidates

    def blind(*args):  # every candidate's cross_ahead_ok forced true (with time to spare too)
        rows = real(*args)
        rows[:, 4:6] = 1.0
        return rows

    monkeypatch.setattr(crossings, "crossing_candidates", blind)
    out = _crawler_meets_runner(closed_loop)
    assert [(c.i, c.j) for c in out["collisions"]] == [(0, 1)]


def test_stop_distance_is_full_braking_after_the_lag_and_delay():
    for v in (0.0, 3.0, 12.0):
        x, u, t, dt = 0.0, v, 0.0, 1e-4
        while u > 0.0:
            if t >= VC.accel_lag + 0.05:
                u = max(u + VC.a_min * dt, 0.0)
            x, t = x + u * dt, t + dt
        assert stop_distance(v, VC) == pytest.approx(x, abs=2e-3)


def test_committed_only_between_the_last_stop_and_the_end_of_the_zone():
    """Committed once full braking (plus the margin) reaches the zone, until past it; negative
    controls: just short of that reach, and beyond the zone's end, it is not committed."""
    v = 8.0
    reach = stop_distance(v, VC) + BC.commit_margin
    before = S_E - CLR - reach
    assert RUNNER not in committed_lanes(ROAD, EGO, before - 0.1, v, BC, VC)
    assert RUNNER in committed_lanes(ROAD, EGO, before + 0.1, v, BC, VC)
    assert RUNNER in committed_lanes(ROAD, EGO, S_E + CLR - 0.1, v, BC, VC)
    assert RUNNER not in committed_lanes(ROAD, EGO, S_E + CLR + 0.1, v, BC, VC)
    assert RUNNER not in committed_lanes(ROAD, EGO, before + 0.1, 0.0, BC, VC)  # it can stop


def test_a_vehicle_standing_in_the_zone_is_never_cleared_ahead_of():
    """A standing vehicle (fastest perceived speed 0 along its lane) never arrives at the zone,
    so the ego may clear it first, unless its box already reaches into the zone: then it never
    leaves (intersection_dense, adv_ctrl, episode 1362199694: CAV 2 standing in lane 12's
    zone on its left turn, CAV 3 committed at 0.5 m/s dropped it and hit it)."""
    s_ego = S_E - CLR - 0.4
    assert _clears_ahead(s_ego, 0.9, S_O - CLR - 0.05, v_runner=0.0)  # before the zone
    assert not _clears_ahead(s_ego, 0.9, S_O - CLR + 0.05, v_runner=0.0)  # in it
    assert not _clears_ahead(s_ego, 0.9, S_O - CLR, v_runner=0.0)  # at its start
    assert not _clears_ahead(s_ego, 0.9, S_O - CLR + 0.05, v_runner=5.0)  # moving in it


def test_a_merge_commits_from_its_wait_point():
    """At a merge the bodies touch before ``s_e - clr`` (the lanes converge): with
    ``merge_commit`` a vehicle that can no longer stop before the wait point is committed,
    standing there too; negative controls: without the field it is not (it is still short of
    ``s_e - clr``), and a vehicle that can stop before the wait point is not either."""
    lane, c = next(
        (ln, c)
        for ln in range(len(ROAD.lanes))
        for c in lane_conflicts(ROAD, ln)
        if c.wait == c.wait
    )
    past = c.wait + 0.5 - BC.commit_margin  # standing: its reach is 0.5 m past the wait point
    assert past + BC.commit_margin < c.s_e - CLR  # short of the point-distance zone
    assert c.other in committed_lanes(ROAD, lane, past, 0.0, BC, VC)
    off = BC.model_copy(update={"merge_commit": False})
    assert c.other not in committed_lanes(ROAD, lane, past, 0.0, off, VC)
    assert c.other not in committed_lanes(ROAD, lane, past - 1.0, 0.0, BC, VC)


def _with_leader(
    s_leader: float, clear_exit: bool = True, v_leader: float = 0.0, follow: bool = True
):
    """The committed ego at speed with the runner far away (it would hurry through, above),
    and a vehicle on the ego lane at ``s_leader`` at ``v_leader`` (standing by default):
    (index, case) of the selection, with ``barrier.clear_exit`` and ``clear_follow`` as
    given."""
    v_ego, s_ego, s_runner = 9.0, S_E - CLR - 0.2 - stop_distance(9.0, VC), S_O - CLR - 32.6
    rows = []
    for ln, s, v in [(EGO, s_ego, v_ego), (RUNNER, s_runner, 9.75), (EGO, s_leader, v_leader)]:
        lane = ROAD.lanes[ln]
        h = float(lane.heading(s))
        rows.append((*lane.position(s), v * np.cos(h), v * np.sin(h)))
    others = np.array(rows)
    update = {"epsilon": (0.0,) * 4, "clear_exit": clear_exit, "clear_follow": follow}
    bc = BC.model_copy(update=update)
    ego_state = np.r_[others[0, :2], float(ROAD.lanes[EGO].heading(s_ego)), v_ego, 0.0, 0.0]
    sel = select(
        EgoView(ego_state, 0, EGO, s_ego, 0.0, False),
        Seen(others, np.array([CAV, HDV, CAV]), {}),
        SelectContext(ROAD, bc, VC),
    )
    return sorted((nb.index, nb.case) for nb in sel.neighbours if nb.index >= 0)


def test_a_zone_the_vehicle_ahead_may_stop_the_ego_in_is_not_cleared_ahead_of():
    """intersection_dense, adv_ctrl, episode 3944714542: CAV 0 committed to cross ahead of a
    crossing HDV behind CAV 1, which slowed in the zone; CAV 0 could no longer clear it, the QP
    went infeasible and the fallback stopped it in the HDV's path. With ``clear_exit`` the
    runner stays a constraint while the vehicle ahead could stop the ego inside the zone (its
    stopping point, less the ego's length and stop margin, short of the zone's end); a vehicle
    far enough past the zone changes nothing; negative control: without the field the runner
    is dropped although the ego may be stopped in its path."""
    exit_end = S_E + CLR  # where the ego's centre has left the zone
    near = exit_end + VC.length + BC.stop_margin - 0.5  # the ego would stand 0.5 m short
    assert _with_leader(near) == [(1, CROSSING), (2, PRECEDING)]
    assert _with_leader(near, clear_exit=False, follow=False) == [(2, PRECEDING)]
    far = exit_end + VC.length + BC.stop_margin + 0.5
    assert _with_leader(far, follow=False) == [(2, PRECEDING)]


def test_a_zone_the_vehicle_ahead_may_hold_the_ego_up_in_is_not_cleared_ahead_of():
    """intersection, adv_ctrl, episode 2: CAV 1, committed to cross ahead of a runner, dropped
    its constraint and was to hurry, but the ellipse of the vehicle ahead held it at its speed;
    0.5 s later it could no longer clear the zone in time, its QP went infeasible and the
    fallback stopped it in the runner's path. With ``clear_follow`` the runner stays a
    constraint while the ego's hurry out of the zone would enter the ellipse of a vehicle
    ahead braking from its slowest speed; a leader far ahead at speed changes nothing;
    negative control: without the field the runner is dropped."""
    exit_end = S_E + CLR
    far = exit_end + VC.length + BC.stop_margin + 0.5  # it cannot stop the ego in the zone
    assert _with_leader(far) == [(1, CROSSING), (2, PRECEDING)]  # but it holds it up
    assert _with_leader(far, follow=False) == [(2, PRECEDING)]
    gone = exit_end + 40.0
    assert _with_leader(gone, v_leader=9.0) == [(2, PRECEDING)]
