"""The CAVs' "clear of your path" bits: the stretches they are made from, the bands they cut
(sound: the truth stays inside), and the intersection standstill they end."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import LineString, Point

from safe_rmm.control.barrier_config import PRECEDING, BarrierConfig
from safe_rmm.control.clear_bits import STEP, clear_lanes, near, stretch
from safe_rmm.control.crossings import project
from safe_rmm.control.lane_reports import SOUND_WITHIN, no_gaps
from safe_rmm.control.neighbours import _clip_to_reports
from tests.control.conftest import intersection_road

CFG = BarrierConfig()
ROAD, _ = intersection_road()
NAMES = {ln.name: ln.id for ln in ROAD.lanes}
PAIRS = [
    (a, b)
    for a in range(len(ROAD.lanes))
    for b in range(len(ROAD.lanes))
    if stretch(ROAD, a, b, CFG) is not None
]
# pairs with arcs outside the stretch (beside a parallel lane, the whole lane is its stretch)
SPLIT = [
    (a, b)
    for a, b in PAIRS
    if stretch(ROAD, a, b, CFG)[0] > 0.0 or stretch(ROAD, a, b, CFG)[1] < ROAD.lanes[a].length
]


def test_a_stretch_holds_every_arc_where_its_lane_runs_near_the_other():
    """Outside the stretch the centre line is at least ``near - STEP / 2`` from the other
    lane's (shapely, every 5 cm); inside, at some arc, it comes within ``near``."""
    assert len(PAIRS) > 50
    for a, b in PAIRS:
        lo, hi = stretch(ROAD, a, b, CFG)
        ln, other = ROAD.lanes[a], LineString(ROAD.lanes[b].points)
        s = np.arange(0.0, ln.length, 0.05)
        dist = np.array([other.distance(Point(p)) for p in ln.position(s)])
        reach = near(ROAD, a, b, CFG)
        outside = (s <= lo) | (s >= hi)
        assert (dist[outside] >= reach - STEP / 2).all(), (a, b)
        assert dist[~outside].min() < reach


def test_the_crossing_of_a_left_turn_and_the_straight_lane_opposite():
    left, straight = NAMES["N0-left"], NAMES["S0-straight"]
    lo, hi = stretch(ROAD, straight, left, CFG)
    assert lo < 94.8 < hi  # the conflict point on the straight lane
    assert stretch(ROAD, left, left, CFG) is None
    assert left in clear_lanes(ROAD, straight, 84.0, {left}, CFG)  # standing short of it
    assert left not in clear_lanes(ROAD, straight, 0.5 * (lo + hi), {left}, CFG)


@settings(max_examples=300, deadline=None)
@given(
    pair=st.sampled_from(SPLIT),
    u=st.floats(0.0, 1.0),
    d=st.floats(-0.5, 0.5),
    w=st.tuples(*[st.floats(-5.5, 5.5)] * 2),
)
def test_a_band_with_the_gap_contains_the_truth_outside_it(pair, u, d, w):
    """Sound: a CAV truly on its reported lane outside the gap (what its bit says), perceived
    within eps, keeps its true offset on the ego lane inside the band that leaves the gap out
    (within SOUND_WITHIN of the ego lane, as the band without gaps)."""
    lane, ego_lane = pair
    ln = ROAD.lanes[lane]
    lo, hi = stretch(ROAD, lane, ego_lane, CFG)
    outside = [(0.0, lo), (hi, ln.length)]
    span = [(a, b) for a, b in outside if b > a]
    a, b = span[0] if u < 0.5 or len(span) == 1 else span[1]
    s = min(max(a + (b - a) * (2 * u % 1.0), 0.0), ln.length)
    truth = ln.position(s, d)
    eps = (5.5, 5.5, 5.5, 5.5)
    z = np.array([[*(truth + np.array(w)), 0.0, 0.0]])
    reports = np.zeros((1, len(ROAD.lanes)))
    reports[0, lane] = max(abs(d), 1e-3)
    gaps = np.array([[lane, lo, hi]], dtype=float)
    _, d_p, _, ed, _, _ = project(ROAD, ego_lane, z, eps)
    args = (ROAD, ego_lane, z, reports, np.array([True]))
    dc, ec = _clip_to_reports(*args, d_p.copy(), ed.copy(), eps, gaps=gaps)
    d0, e0 = _clip_to_reports(*args, d_p.copy(), ed.copy(), eps, gaps=no_gaps(1))
    _, d_true = ROAD.lanes[ego_lane].to_frenet(truth[None])
    in_box = d_p[0] - ed[0] - 1e-9 <= d_true[0] <= d_p[0] + ed[0] + 1e-9
    if in_box and abs(d_true[0]) <= SOUND_WITHIN:
        assert dc[0] - ec[0] - 1e-6 <= d_true[0] <= dc[0] + ec[0] + 1e-6
    assert dc[0] - ec[0] >= d0[0] - e0[0] - 1e-12 and dc[0] + ec[0] <= d0[0] + e0[0] + 1e-12


def _standstill(clear_bits: bool):
    """Episode 4177020438 of the intersection (keep_lane_max over the robust MPC, no noise):
    its env after 10 s and the CAVs' neighbours then."""
    from safe_rmm.eval.envspec import EnvSpec
    from safe_rmm.eval.policies import PolicySpec
    from safe_rmm.settings import load_config

    cfg = load_config("intersection", None, (f"barrier.clear_bits={str(clear_bits).lower()}",))
    env = EnvSpec(cfg, "none", "robust_mpc")()
    policy = PolicySpec("scripted", "keep_lane_max")(env)
    obs, _ = env.reset(seed=4177020438)
    policy.reset(4177020438)
    while env.world.time < 10.0 - 1e-6:
        obs, *_ = env.step(policy.act(obs))
    return env


@pytest.mark.parametrize("clear_bits", [True, False])
def test_two_cavs_short_of_their_crossing_no_longer_hold_each_other(clear_bits):
    """Without the bits CAV 0 (N0-left) and CAV 1 (S0-straight) both stand short of the box
    from 8 s on, each taking the other for one standing in its path (the negative control);
    with them, CAV 0 (first by index) crosses while CAV 1 waits."""
    env = _standstill(clear_bits)
    w = env.world
    i0, i1 = (int(i) for i in w.cav_idx[:2])
    assert (int(w.lane[i0]), int(w.lane[i1])) == (NAMES["N0-left"], NAMES["S0-straight"])
    sels = env._parts.controller.selections(env._scene())
    cases = {nb.index: nb.case for nb in sels[0].neighbours}
    if clear_bits:
        assert w.s[i0] > 90.0 and w.state[i0, 3] > 3.0  # through the conflict point, moving
        assert cases.get(i1) != PRECEDING
        assert w.s[i1] < 90.0  # CAV 1 still waits short of its zone
    else:
        assert w.s[i0] < 82.0 and w.state[i0, 3] < 0.1
        assert cases.get(i1) == PRECEDING


def _past_the_crossing(gaps):
    """Case (iii) candidates of a CAV standing on S0-straight short of the box (83.3 m) when a
    CAV on N0-left is perceived 10 m past their conflict point (s = 100 m, eps 5.5)."""
    from safe_rmm.control.crossings import _candidates
    from safe_rmm.control.selection_inputs import EgoView, Marks, Seen, SelectContext
    from safe_rmm.sim.dynamics import VehicleConfig

    straight, left = NAMES["S0-straight"], NAMES["N0-left"]
    ln_e, ln_o = ROAD.lanes[straight], ROAD.lanes[left]
    z = np.zeros((2, 4))
    z[0, :2] = ln_e.position(83.3)
    z[1, :2] = ln_o.position(100.0)
    h = float(ln_o.heading(100.0))
    z[1, 2:] = 6.4 * np.array([np.cos(h), np.sin(h)])
    reports = np.zeros((2, len(ROAD.lanes)))
    reports[0, straight] = reports[1, left] = 0.5
    ego = EgoView(np.array([*z[0, :2], 0.5 * np.pi, 0.0, 0.0, 0.0]), 0, straight, 83.3, 0.0, False)
    seen = Seen(
        z, np.zeros(2, dtype=np.int64), {0: frozenset(), 1: frozenset()}, reports, None, gaps
    )
    marks = Marks(np.full(2, -1, dtype=np.int64), np.array([True, True]))
    cands, _ = _candidates(ego, seen, SelectContext(ROAD, CFG, VehicleConfig()), marks)
    return [c.j for c in cands]


def test_a_cav_past_its_stretch_is_past_the_crossing():
    """Its perceived box (7.8 m each way along N0-left) reaches back before the zone's end (the
    conflict point at 90 m plus zone_clear), so without the bit it stays a candidate; its bit
    says it is outside the stretch, and the box's front end is past the stretch: it is past."""
    left, straight = NAMES["N0-left"], NAMES["S0-straight"]
    lo, hi = stretch(ROAD, left, straight, CFG)
    assert lo < 90.0 < hi < 100.0 + 7.8
    assert _past_the_crossing(None) == [1]
    assert _past_the_crossing(np.array([[-1.0, -1, -1], [left, lo, hi]])) == []
