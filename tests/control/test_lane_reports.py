"""Lane reports (V2V, V2I map-matching) and how they narrow the robust selection."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from safe_rmm.control.barrier_config import PRECEDING, BarrierConfig
from safe_rmm.control.crossings import project
from safe_rmm.control.lane_reports import SAMPLE_SLACK, SOUND_WITHIN
from safe_rmm.control.neighbours import _clip_to_reports, select
from safe_rmm.control.selection_inputs import EgoView, Seen, SelectContext
from safe_rmm.env.perception import CENTRED, lane_reports
from safe_rmm.sim.dynamics import VehicleConfig
from safe_rmm.sim.road import Road, project_points
from tests.control.conftest import ClosedLoop, highway_road, intersection_road

VC = VehicleConfig()


def test_hdv_on_a_shared_approach_matches_every_movement():
    road, _ = intersection_road()
    names = {ln.name: ln.id for ln in road.lanes}
    loop = ClosedLoop(
        road,
        (names["S1-straight"], 20.0, 5.0),
        [
            (names["W0-straight"], 30.0, 10.0, "runner"),
            (names["W0-straight"], 120.0, 10.0, "runner"),
        ],
    )
    rep = lane_reports(loop.world)
    on = {road.lanes[k].name for k in np.nonzero(rep[1])[0]}
    assert on == {"W0-straight", "W0-left"}  # the turn is not known on the approach
    past = {road.lanes[k].name for k in np.nonzero(rep[2])[0]}
    assert past == {"W0-straight", "N0-left"}  # past the junction: the exit both lanes share
    assert {road.lanes[k].name for k in np.nonzero(rep[0])[0]} == {"S1-straight"}  # CAV


def test_cav_changing_lanes_reports_both_lanes():
    road = highway_road()
    loop = ClosedLoop(road, (1, 50.0, 10.0), [(0, 80.0, 8.0, "idm")])
    w = loop.world
    w.set_lane(0, 2)  # a change to the left: the CAV is now 3.75 m right of lane 2's centre
    rep = lane_reports(w)
    assert w.d[0] < -1.0
    assert set(np.nonzero(rep[0])[0]) == {1, 2}
    assert rep[0, 1] == rep[0, 2] == 0.5 * 3.75 + 0.25  # whole lanes while off-centre
    assert set(np.nonzero(rep[1])[0]) == {0} and rep[1, 0] == CENTRED


def _highway(others, cfg):
    """``others``: (x, y_perceived, vx, vy, y_true) each; reports from the true y."""
    road = highway_road()
    z = np.array([[0.0, 3.75, 10.0, 0.0]] + [list(o[:4]) for o in others], dtype=float)
    ego = np.array([0.0, 3.75, 0.0, 10.0, 0.0, 0.0])
    kind = np.array([0] + [1] * len(others))
    reports = np.zeros((len(z), len(road.lanes)))
    for j, y in enumerate([3.75] + [o[4] for o in others]):
        reports[j, int(round(y / 3.75))] = CENTRED
    return select(
        EgoView(ego, 0, 1, 50.0, 0.0, False),
        Seen(z, kind, None, reports),
        SelectContext(road, cfg, VC),
    )


def test_reports_remove_the_lateral_ambiguity_of_the_error_box():
    # an HDV in lane 0, perceived 5 m towards the ego lane (err within eps = 5.5)
    others = [(15.0, 0.0 + 5.0, 8.0, 0.0, 0.0)]
    blind = _highway(others, BarrierConfig(lane_reports="none"))
    told = _highway(others, BarrierConfig(lane_reports="all"))
    cav_only = _highway(others, BarrierConfig(lane_reports="cav"))
    assert [(n.index, n.case) for n in blind.neighbours] == [(1, PRECEDING)]
    assert told.neighbours == []
    assert [(n.index, n.case) for n in cav_only.neighbours] == [(1, PRECEDING)]  # an HDV


def test_a_reported_vehicle_in_the_ego_lane_stays_constrained():
    others = [(15.0, 3.75 - 5.0, 8.0, 0.0)]  # truly in lane 1, perceived near lane 0
    road = highway_road()
    z = np.array([[0.0, 3.75, 10.0, 0.0]] + [list(o) for o in others], dtype=float)
    reports = np.zeros((2, len(road.lanes)))
    reports[:, 1] = CENTRED
    sel = select(
        EgoView(np.array([0.0, 3.75, 0.0, 10.0, 0.0, 0.0]), 0, 1, 50.0, 0.0, False),
        Seen(z, np.array([0, 1]), None, reports),
        SelectContext(road, BarrierConfig(), VC),
    )
    assert [(n.index, n.case) for n in sel.neighbours] == [(1, PRECEDING)]


@settings(max_examples=200, deadline=None, derandomize=True)
@given(
    lane=st.integers(0, 15),
    s=st.floats(0.0, 150.0),
    d=st.floats(-2.0, 2.0),
    w=st.tuples(*[st.floats(-5.5, 5.5)] * 2),
    ego_lane=st.integers(0, 15),
    ego_s=st.floats(0.0, 150.0),
)
@example(lane=1, s=85.45, d=0.52, w=(-4.5, 3.45), ego_lane=15, ego_s=0.0)  # 2 cm out before
def test_clipped_interval_contains_the_truth(lane, s, d, w, ego_lane, ego_s):
    """Sound: a vehicle truly on its reported lane, perceived within eps, keeps its true
    offset on the ego lane inside the clipped interval (intersection: curved lanes), within
    SOUND_WITHIN of the ego lane (a random search of 20000 cases found 16 misses of 1-3 cm
    before the samples reached radius + half and the band took SAMPLE_SLACK, 0 after)."""
    road, _ = intersection_road()
    ln = road.lanes[lane]
    s = min(s, ln.length)
    truth = ln.position(s, d)
    eps = (5.5, 5.5, 5.5, 5.5)
    z = np.array([[*(truth + np.array(w)), 0.0, 0.0]])
    reports = np.zeros((1, len(road.lanes)))
    reports[0, lane] = max(abs(d), 1e-3)
    s_p, d_p, _, ed, _, _ = project(road, ego_lane, z, eps)
    dc, ec = _clip_to_reports(
        road, ego_lane, z, reports, np.array([True]), d_p.copy(), ed.copy(), eps
    )
    _, d_true = road.lanes[ego_lane].to_frenet(truth[None])
    in_box = d_p[0] - ed[0] - 1e-9 <= d_true[0] <= d_p[0] + ed[0] + 1e-9
    if (
        in_box and abs(d_true[0]) <= SOUND_WITHIN
    ):  # (the enclosing box of a rotated frame may not hold the projection)
        assert dc[0] - ec[0] - 1e-6 <= d_true[0] <= dc[0] + ec[0] + 1e-6
    assert ec[0] <= ed[0] + 1e-12


@pytest.mark.parametrize("scenario", ["highway", "intersection"])
def test_band_kernel_equals_the_numpy_form(scenario):
    """``report_bands`` (numba) gives the plain numpy form's intervals bit for bit, on the
    perceived scenes of real closed-loop episodes under rand noise."""
    from safe_rmm import make_env
    from safe_rmm.control.neighbours import _reported

    env = make_env(scenario, noise="rand")
    cfg = BarrierConfig()
    checked = 0
    for seed in range(2):
        env.reset(seed=seed)
        while env.agents and env.world.time < 6.0:
            w = env.world
            rep = lane_reports(w)
            for k, i in enumerate(w.cav_idx):
                z = env.perceived[k]
                used = _reported(rep, w.kind, cfg)
                args = (w.road, int(w.lane[i]), z, rep, used)
                _, d, _, ed, _, _ = project(w.road, int(w.lane[i]), z, cfg.epsilon)
                got = _clip_to_reports(*args, d.copy(), ed.copy(), cfg.epsilon)
                ref = _clip_numpy(*args, d.copy(), ed.copy(), cfg.epsilon)
                np.testing.assert_array_equal(got[0], ref[0])
                np.testing.assert_array_equal(got[1], ref[1])
                checked += 1
            env.step({a: 0 for a in env.agents})
    assert checked > 100


def _clip_numpy(
    road: Road,
    lane: int,
    others: np.ndarray,
    reports: np.ndarray,
    used: np.ndarray,
    d: np.ndarray,
    ed: np.ndarray,
    eps,
    step: float = 1.0,
) -> tuple[np.ndarray, np.ndarray]:
    """The plain numpy form of ``neighbours._clip_to_reports`` (its reference)."""
    radius = float(np.hypot(eps[0], eps[1]))
    lo, hi = d - ed, d + ed
    ego_ln = road.lanes[lane]
    for j in np.nonzero(used)[0]:
        b_lo, b_hi = np.inf, -np.inf
        for other in np.nonzero(reports[j])[0]:
            ln = road.lanes[other]
            s_j = project_points(np.ascontiguousarray(others[j : j + 1, :2]), ln.points, ln.cum_s)[
                0
            ][0]
            half = float(reports[j, other])
            reach = radius + half
            ss = np.clip(np.arange(s_j - reach, s_j + reach + step, step), 0.0, ln.length)
            _, dd, _ = project_points(ln.position(ss), ego_ln.points, ego_ln.cum_s)
            b_lo = min(b_lo, float(dd.min()) - half - SAMPLE_SLACK)
            b_hi = max(b_hi, float(dd.max()) + half + SAMPLE_SLACK)
        new_lo, new_hi = max(lo[j], b_lo), min(hi[j], b_hi)
        if new_lo <= new_hi:
            lo[j], hi[j] = new_lo, new_hi
    return 0.5 * (lo + hi), 0.5 * (hi - lo)


@pytest.mark.parametrize("scenario", ["intersection", "intersection_dense", "highway"])
def test_the_roads_bend_within_the_sampling_slack(scenario):
    """SAMPLE_SLACK assumes curvatures up to 0.2 1/m on every lane (samples 1 m apart)."""
    from safe_rmm.scenarios import SCENARIOS
    from safe_rmm.settings import load_config

    cfg = load_config(scenario).scenario
    road = SCENARIOS[cfg.name].layout(cfg).road
    worst = max(float(np.abs(ln.kappa).max()) if len(ln.kappa) else 0.0 for ln in road.lanes)
    assert worst <= 0.2
    assert 1.0**2 * (2 * 0.2) / 8 <= SAMPLE_SLACK


@pytest.mark.xfail(strict=True, reason="open: a 3 mm miss that random search found (2026-12-24)")
def test_the_found_3_mm_miss_is_still_open():
    """A randomised run of the property above found the truth 3.1 mm outside the clipped
    interval (6.9327 against 6.9358 m) for a vehicle on lane 13 at its arc length 81.5, on its
    centre line, perceived (1.25, 1.0) m off, seen from ego lane 11; the property runs
    derandomised (the same 200 cases every run) so that the suite is deterministic, and this
    case stays here until the bands cover it."""
    test_clipped_interval_contains_the_truth.hypothesis.inner_test(
        lane=13, s=81.5, d=0.0, w=(1.25, 1.0), ego_lane=11, ego_s=0.0
    )
