"""HDV behaviours: the IDM formula, closed-loop car following, stop-and-go, red-light runners,
MOBIL lane changes."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from safe_rmm.scenarios import SCENARIOS
from safe_rmm.scenarios.highway import HighwayConfig
from safe_rmm.scenarios.highway import build_road as build_highway
from safe_rmm.scenarios.intersection import IntersectionConfig
from safe_rmm.scenarios.intersection import build_road as build_intersection
from safe_rmm.sim.drivers import IDM, RUNNER, STOP_GO, DriverConfig, HdvDrivers, StopGo
from safe_rmm.sim.dynamics import VehicleConfig
from safe_rmm.sim.tracking import idm_accel
from safe_rmm.sim.world import CAV, HDV, World

DC = DriverConfig()
IDM_ARGS = (DC.idm_a_max, DC.idm_b, DC.idm_headway, DC.idm_s0, DC.idm_delta)
TICK = 0.05
VC = VehicleConfig()


def idm(v, v_lead, gap, v0, has_leader=True, args=IDM_ARGS):
    return float(idm_accel(v, v_lead, gap, v0, *args, has_leader))


def s_eq(v, v0, a=IDM_ARGS):
    """IDM equilibrium gap at speed v behind a leader at the same speed."""
    _, _, headway, s0, delta = a
    return (s0 + v * headway) / np.sqrt(1 - (v / v0) ** delta)


# ------------------------------------------------------------------------- IDM formula
@pytest.mark.parametrize("v", [0.0, 3.0, 10.0, 14.9, 18.0])
def test_idm_free_road(v):
    v0 = 15.0
    free = DC.idm_a_max * (1 - (v / v0) ** DC.idm_delta)
    assert idm(v, 0.0, 50.0, v0, has_leader=False) == pytest.approx(free, abs=1e-12)
    # a leader very far ahead makes no difference
    assert idm(v, v, 1e6, v0) == pytest.approx(free, abs=1e-6)
    if v > v0:
        assert free < 0  # above the desired speed IDM slows down


@settings(max_examples=200, deadline=None)
@given(st.floats(0.5, 25.0), st.floats(1.02, 3.0))
def test_idm_equilibrium_gap(v, ratio):
    v0 = v * ratio
    se = s_eq(v, v0)
    assert idm(v, v, se, v0) == pytest.approx(0.0, abs=1e-9)
    assert idm(v, v, 0.9 * se, v0) < 0 < idm(v, v, 1.1 * se, v0)


@pytest.mark.parametrize(
    ("v", "v_lead", "gap"),
    [(10.0, 6.0, 15.0), (3.0, 8.0, 4.0), (12.0, 12.0, 30.0), (0.0, 0.0, 2.5)],
)
def test_idm_hand_computation(v, v_lead, gap):
    a, b, headway, s0, delta = IDM_ARGS
    v0 = 14.0
    s_star = s0 + max(0.0, v * headway + v * (v - v_lead) / (2 * np.sqrt(a * b)))
    expected = a * (1 - (v / v0) ** delta - (s_star / gap) ** 2)
    assert idm(v, v_lead, gap, v0) == pytest.approx(expected, rel=1e-12, abs=1e-12)


def test_idm_brakes_when_closing_fast():
    v0 = 15.0
    a = idm(15.0, 5.0, 20.0, v0)
    assert a < -DC.idm_b  # beyond the comfortable deceleration
    # and stronger than at the same gap without a speed difference
    assert a < idm(15.0, 15.0, 20.0, v0) < 0
    # a stopped obstacle close ahead asks for more than full braking
    assert idm(10.0, 0.0, 5.0, v0) < VC.a_min


@settings(max_examples=200, deadline=None)
@given(st.floats(0.0, 25.0), st.floats(0.0, 25.0), st.floats(0.5, 80.0), st.floats(0.1, 10.0))
def test_idm_monotone(v, v_lead, gap, dgap):
    v0 = 20.0
    a = idm(v, v_lead, gap, v0)
    assert a <= DC.idm_a_max
    assert idm(v, v_lead, gap + dgap, v0) >= a  # more room, more acceleration
    assert idm(v, v_lead + 1.0, gap, v0) >= a  # faster leader, more acceleration
    assert idm(v + 1.0, v_lead, gap, v0) <= a  # faster self, less acceleration


# ---------------------------------------------------------------------- world helpers
HWY = build_highway(HighwayConfig())


def make_world(road, rows, kinds, lanes, behaviour, v_des, stop_go=None, cfg=DC, vehicle=VC):
    """Vehicles on lane centres: ``rows`` = (s, v) each; HDV settings in world order."""
    state = np.zeros((len(rows), 6))
    for k, (s, v) in enumerate(rows):
        lane = road.lanes[lanes[k]]
        state[k, :2] = lane.position(s)
        state[k, 2] = lane.heading(s)
        state[k, 3] = v
    kind = np.asarray(kinds)
    drivers = HdvDrivers(np.nonzero(kind == HDV)[0], behaviour, v_des, stop_go, cfg)
    return World(road, vehicle, state, kind, np.asarray(lanes), drivers, 0.01, road.lanes[0].width)


def run(world, seconds, cav_cmd=None, record=None):
    """Step ``seconds`` with fixed CAV commands; ``record(world)`` after every tick."""
    n_cav = len(world.cav_idx)
    cmd = np.zeros((n_cav, 2)) if cav_cmd is None else np.tile(cav_cmd, (n_cav, 1))
    out = []
    for _ in range(int(round(seconds / TICK))):
        world.step(cmd, TICK)
        if record is not None:
            out.append(record(world))
    return np.array(out)


# ----------------------------------------------------------------- IDM closed loop
@pytest.mark.parametrize(
    ("v_lead", "v_follow", "gap0"), [(5.0, 12.0, 35.0), (8.0, 8.0, 10.0), (2.0, 14.0, 60.0)]
)
def test_idm_follower_never_hits_slower_leader(v_lead, v_follow, gap0):
    """A CAV leader cruising at a constant low speed, an IDM HDV catching up from behind: no
    collision, and the follower settles at the leader's speed and the equilibrium gap."""
    v0 = 15.0
    w = make_world(
        HWY,
        [(200.0, v_lead), (200.0 - gap0 - VC.length, v_follow)],
        [CAV, HDV],
        [1, 1],
        [IDM],
        [v0],
    )
    rec = run(w, 60.0, record=lambda w: (w.gap[1], w.leader[1], w.state[1, 3]))
    assert w.collisions == []
    assert np.all(rec[:, 1] == 0), "the leader is seen throughout"
    assert rec[:, 0].min() > 0.5 * DC.idm_s0
    assert w.state[1, 3] == pytest.approx(v_lead, abs=0.05)
    assert w.gap[1] == pytest.approx(s_eq(v_lead, v0), abs=0.1)


@pytest.mark.parametrize(("v", "gap0"), [(7.0, 8.0), (9.0, 12.0), (9.0, 30.0)])
def test_idm_follower_survives_stop_and_go_leader(v, gap0):
    """An IDM HDV behind the stop-and-go HDV (same lane, short gap) brakes in time."""
    sg = StopGo(t_brake=2.0, decel=6.0, v_stop=0.5, hold=1.5, reaccel=2.0)
    w = make_world(
        HWY,
        [(200.0, v), (200.0 - gap0 - VC.length, v)],
        [HDV, HDV],
        [1, 1],
        [STOP_GO, IDM],
        [v, 15.0],
        stop_go=sg,
    )
    rec = run(w, 25.0, record=lambda w: (w.gap[1], w.state[0, 3], w.state[1, 3]))
    assert w.collisions == []
    assert rec[:, 0].min() > 0.0
    assert rec[:, 1].min() <= sg.v_stop + 0.1  # the leader did stop
    assert rec[:, 2].min() < rec[0, 2] - 3.0  # and the follower had to slow down


def test_idm_follower_never_collides_random_leaders():
    """Seeded random piecewise-constant leader speeds (0 to 12 m/s, changed every 2 s at full
    acceleration or braking)."""
    rng = np.random.default_rng(11)
    for _ in range(6):
        v0 = rng.uniform(10.0, 18.0)
        w = make_world(
            HWY,
            [(150.0, 8.0), (150.0 - s_eq(8.0, v0) - VC.length, 8.0)],
            [CAV, HDV],
            [1, 1],
            [IDM],
            [v0],
        )
        min_gap = np.inf
        for _ in range(10):
            target = rng.uniform(0.0, 12.0)
            for _ in range(int(2.0 / TICK)):
                a = np.clip(3.0 * (target - w.state[0, 3]), VC.a_min, VC.a_max)
                w.step(np.array([[a, 0.0]]), TICK)
                min_gap = min(min_gap, w.gap[1])
        assert w.collisions == []
        assert min_gap > 0.0


# ------------------------------------------------------------------------ stop and go
def test_stop_and_go_brakes_to_standstill_and_reaccelerates():
    sg = StopGo(t_brake=3.0, decel=6.0, v_stop=0.5, hold=2.0, reaccel=2.0)
    v_des = 8.0
    w = make_world(HWY, [(100.0, v_des)], [HDV], [1], [STOP_GO], [v_des], stop_go=sg)
    rec = run(w, 20.0, record=lambda w: (w.time, w.state[0, 3], w.state[0, 4]))
    t, v, a = rec.T
    assert np.all(np.abs(v[t < sg.t_brake] - v_des) < 1e-6)  # cruising before the onset
    k_min = int(np.argmin(v))
    braking = (t > sg.t_brake + 0.5) & (v > 2.0) & (t < t[k_min])
    assert braking.any()
    assert np.all(a[braking] <= -min(sg.decel, -VC.a_min) + 0.1)  # hard braking
    assert v[k_min] <= sg.v_stop + 0.1
    # it holds near standstill for about ``hold`` seconds
    slow = t[v <= sg.v_stop + 0.1]
    assert slow.max() - slow.min() >= sg.hold - 0.2
    # then re-accelerates, starting at ``reaccel`` (IDM with a_max = reaccel), back to the
    # desired speed
    after = t > t[k_min] + sg.hold
    assert a[after].max() == pytest.approx(sg.reaccel, abs=0.05)
    assert np.all(a[after] <= sg.reaccel + 1e-9)
    assert v[-1] == pytest.approx(v_des, abs=0.2)
    assert w.collisions == []


@pytest.mark.parametrize("seed", range(8))
def test_highway_stop_and_go_vehicle(seed):
    """In the highway scenario one HDV stops (<= stop_go_min_speed + small) and restarts; the
    CAVs brake so that nobody hits it."""
    cfg = HighwayConfig()
    scen = SCENARIOS["highway"]
    layout = scen.layout(cfg)
    sp = scen.spawn(cfg, layout, np.random.default_rng(seed), VC)
    hdv = np.nonzero(sp.kind == HDV)[0]
    drivers = HdvDrivers(hdv, sp.behaviour, sp.v_des, sp.stop_go, DC)
    w = World(layout.road, VC, sp.state, sp.kind, sp.lane, drivers, 0.01, cfg.lane_width)
    k = int(np.nonzero(sp.behaviour == STOP_GO)[0][0])
    i = hdv[k]
    rec = run(w, 25.0, cav_cmd=np.array([VC.a_min, 0.0]), record=lambda w: (w.time, w.state[i, 3]))
    t, v = rec.T
    assert w.collisions == []
    assert v.min() <= cfg.stop_go_min_speed + 0.1
    t_stop = t[np.argmin(v)]
    assert t_stop > sp.stop_go.t_brake
    assert v[-1] >= sp.v_des[k] - 0.3  # back to its cruising speed
    others = [j for j in range(len(hdv)) if j != k]
    for j in others:  # the other HDVs just cruise
        assert w.state[hdv[j], 3] == pytest.approx(sp.v_des[j], abs=0.2)


# --------------------------------------------------------------------- red-light runners
@pytest.fixture(scope="module")
def crossroad():
    cfg = IntersectionConfig()
    road, index = build_intersection(cfg)
    return road, index


def test_runner_ignores_cav_in_front(crossroad):
    """A runner with a stopped CAV 40 m ahead in its lane keeps its speed into the collision;
    an IDM HDV in the same place stops behind the CAV."""
    road, index = crossroad
    lane = index[("E", 0, "straight")]
    v = 10.0
    for behaviour in (RUNNER, IDM):
        w = make_world(
            road,
            [(70.0, 0.0), (70.0 - 40.0 - VC.length, v)],
            [CAV, HDV],
            [lane, lane],
            [behaviour],
            [v],
        )
        leaders, speeds = [], []
        while w.time < 8.0 and not w.collisions:
            w.step(np.zeros((1, 2)), TICK)
            leaders.append(w.leader[1])
            speeds.append(w.state[1, 3])
        assert leaders[0] == 0  # the CAV is detected as its leader either way
        if behaviour == RUNNER:
            assert len(w.collisions) == 1
            c = w.collisions[0]
            assert (c.i, c.j) == (0, 1)
            assert c.time == pytest.approx(40.0 / v, abs=0.1)
            assert c.rel_speed == pytest.approx(v, abs=0.1)
            np.testing.assert_allclose(speeds[:-1], v, atol=1e-6)
        else:
            assert w.collisions == []
            assert speeds[-1] < 0.1


def test_runner_holds_its_desired_speed(crossroad):
    road, index = crossroad
    lane = index[("W", 1, "straight")]
    w = make_world(
        road,
        [(10.0, 7.0), (10.0, 12.0)],
        [HDV, HDV],
        [lane, index[("E", 1, "straight")]],
        [RUNNER, RUNNER],
        [10.0, 10.0],
    )
    v = run(w, 6.0, record=lambda w: w.state[:, 3].copy())
    np.testing.assert_allclose(v[-1], 10.0, atol=0.01)
    # first-order convergence at runner_gain (lag and the 0.05 s tick slow it a bit)
    t = TICK * np.arange(1, len(v) + 1)
    k = int(np.argmin(np.abs(t - 1.0)))
    expected = 10.0 + (np.array([7.0, 12.0]) - 10.0) * np.exp(-DC.runner_gain * t[k])
    np.testing.assert_allclose(v[k], expected, atol=0.25)
    # monotone approach from either side, no overshoot
    assert np.all(np.diff(v[:, 0]) >= -1e-9) and np.all(v[:, 0] <= 10.0 + 1e-9)
    assert np.all(np.diff(v[:, 1]) <= 1e-9) and np.all(v[:, 1] >= 10.0 - 1e-9)


def test_runners_in_intersection_scenario_keep_speed():
    """Over seeded intersection spawns, runners hold their speed whatever the CAVs do (here the
    CAVs stop) until they are in a collision."""
    cfg = IntersectionConfig()
    scen = SCENARIOS["intersection"]
    layout = scen.layout(cfg)
    for seed in range(10):
        sp = scen.spawn(cfg, layout, np.random.default_rng(seed), VC)
        hdv = np.nonzero(sp.kind == HDV)[0]
        drivers = HdvDrivers(hdv, sp.behaviour, sp.v_des, sp.stop_go, DC)
        w = World(layout.road, VC, sp.state, sp.kind, sp.lane, drivers, 0.01, cfg.lane_width)
        assert np.all(sp.behaviour == RUNNER)
        for _ in range(int(8.0 / TICK)):
            w.step(np.tile([VC.a_min, 0.0], (len(w.cav_idx), 1)), TICK)
            for k, i in enumerate(hdv):
                if not w.crashed[i]:
                    assert w.state[i, 3] == pytest.approx(sp.v_des[k], abs=1e-6)
                    assert abs(w.d[i]) < 0.05  # and stay in their lane


# ------------------------------------------------------------------------------- MOBIL
MOBIL = DriverConfig(mobil=True)


def test_mobil_fast_hdv_overtakes_slow_one():
    """Vehicle 0 (fast, desired 15 m/s) behind vehicle 1 (slow, 5 m/s) in the middle lane."""
    rows = [(90.0, 10.0), (120.0, 5.0)]
    w = make_world(HWY, rows, [HDV, HDV], [1, 1], [IDM, IDM], [15.0, 5.0], cfg=MOBIL)
    rec = run(w, 1.0, record=lambda w: w.lane[0])
    assert rec[0] != 1, "the change starts at the first MOBIL decision"
    target = int(rec[0])
    d = run(w, 20.0, record=lambda w: (w.d[0], w.lane[0]))
    assert np.all(d[:, 1] == target)
    assert abs(d[-1, 0]) < 0.05  # centred on the new lane
    # it moves over without leaving the corridor: from one lane width off, with at most a
    # small overshoot past the new centre line (pure pursuit behind the steering lag)
    d0 = d[0, 0]
    assert abs(d0) > 3.0
    assert np.all(np.abs(d[:, 0]) <= abs(d0) + 1e-9)
    assert np.all(d[:, 0] * np.sign(d0) >= -0.15)
    assert w.s[0] > w.s[1] + 20.0  # and gone past
    assert w.collisions == []
    # without MOBIL it stays behind in its lane
    w = make_world(HWY, rows, [HDV, HDV], [1, 1], [IDM, IDM], [15.0, 5.0])
    run(w, 21.0)
    assert list(w.lane) == [1, 1] and w.s[0] < w.s[1] and w.collisions == []


def test_mobil_picks_the_free_side():
    """Left lane blocked alongside: the fast vehicle moves right."""
    rows = [(90.0, 10.0), (120.0, 5.0), (90.0, 10.0)]
    w = make_world(HWY, rows, [HDV] * 3, [1, 1, 2], [IDM] * 3, [15.0, 5.0, 10.0], cfg=MOBIL)
    run(w, 0.5)
    assert w.lane[0] == 0


@pytest.mark.parametrize(("b_safe", "changes"), [(4.0, False), (1e9, True)])
def test_mobil_respects_safety_criterion(b_safe, changes):
    """Left lane blocked alongside, right lane has a fast vehicle close behind: a selfish driver
    (politeness 0) changes in only if the new follower may brake beyond mobil_b_safe."""
    rows = [(90.0, 10.0), (120.0, 5.0), (90.0, 10.0), (78.0, 16.0)]
    cfg = DriverConfig(mobil=True, mobil_politeness=0.0, mobil_b_safe=b_safe)
    w = make_world(HWY, rows, [HDV] * 4, [1, 1, 2, 0], [IDM] * 4, [15.0, 5.0, 10.0, 16.0], cfg=cfg)
    run(w, 0.5)
    assert w.lane[0] == (0 if changes else 1)


def test_mobil_two_vehicles_never_take_the_same_gap():
    """Regression: the slow leader (decided first) yields, and the fast follower deciding in the
    same MOBIL call must see that (it used to follow it into the same lane, and they went on
    swapping lanes together)."""
    rows = [(120.0, 5.0), (90.0, 10.0)]
    w = make_world(HWY, rows, [HDV, HDV], [1, 1], [IDM, IDM], [5.0, 15.0], cfg=MOBIL)
    lanes = run(w, 20.0, record=lambda w: w.lane.copy())
    assert np.all(lanes[:, 0] != lanes[:, 1]) or w.s[1] > w.s[0]
    assert lanes[0, 0] != lanes[0, 1]
    assert w.s[1] > w.s[0] + 20.0  # the fast one got past
    assert w.collisions == []


def test_mobil_leaves_non_idm_vehicles_alone(crossroad):
    road, index = crossroad
    lane = index[("E", 1, "straight")]
    sg = StopGo(1.0, 6.0, 0.5, 1.0, 2.0)
    w = make_world(
        HWY,
        [(60.0, 12.0), (100.0, 3.0)],
        [HDV, HDV],
        [1, 1],
        [STOP_GO, RUNNER],
        [14.0, 3.0],
        stop_go=sg,
        cfg=MOBIL,
    )
    run(w, 3.0)
    assert list(w.lane) == [1, 1]
    w = make_world(
        road,
        [(10.0, 10.0), (40.0, 2.0)],
        [HDV, HDV],
        [lane, lane],
        [RUNNER, RUNNER],
        [10.0, 2.0],
        cfg=MOBIL,
    )
    run(w, 2.0)
    assert list(w.lane) == [lane, lane]
