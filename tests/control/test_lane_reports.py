"""Lane reports (V2V, V2I map-matching) and how they narrow the robust selection."""

from __future__ import annotations

from typing import NamedTuple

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
    c = _clipped(road, (lane, min(s, road.lanes[lane].length), d, w), ego_lane)
    if (
        c.in_box and abs(c.truth) <= SOUND_WITHIN
    ):  # (the enclosing box of a rotated frame may not hold the projection)
        assert c.lo - 1e-6 <= c.truth <= c.hi + 1e-6
    assert c.half <= c.box_half + 1e-12


class Clipped(NamedTuple):
    """One case of the soundness property: the truth's offset on the ego lane [m], whether it
    lies in the error box's projection, the clipped interval [lo, hi] [m], its half-width and
    the box's [m]."""

    truth: float
    in_box: bool
    lo: float
    hi: float
    half: float
    box_half: float


def _clipped(road: Road, where: tuple, ego_lane: int) -> Clipped:
    """The clipped interval on ``ego_lane`` of a vehicle at ``where`` = (lane, s, d [m],
    perception error (x, y) [m]), reported on its lane (band half-width |d|), eps 5.5."""
    lane, s, d, w = where
    truth = road.lanes[lane].position(s, d)
    eps = (5.5,) * 4
    z = np.array([[*(truth + np.asarray(w)), 0.0, 0.0]])
    reports = np.zeros((1, len(road.lanes)))
    reports[0, lane] = max(abs(d), 1e-3)
    _, d_p, _, ed, _, _ = project(road, ego_lane, z, eps)
    dc, ec = _clip_to_reports(
        road, ego_lane, z, reports, np.array([True]), d_p.copy(), ed.copy(), eps
    )
    d_true = float(road.lanes[ego_lane].to_frenet(truth[None])[1][0])
    in_box = bool(d_p[0] - ed[0] - 1e-9 <= d_true <= d_p[0] + ed[0] + 1e-9)
    return Clipped(d_true, in_box, dc[0] - ec[0], dc[0] + ec[0], ec[0], ed[0])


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


# misses a random search found (lane, s, d, perception error (x, y), ego lane): 3 mm at 6.93 m
# from the ego lane, 1 mm at 6.33 m (the nearest in 3.3 million cases)
MISSES = [
    (13, 81.5, 0.0, (1.25, 1.0), 11),
    (1, 83.48368405404963, 0.6131377835075931, (-3.7922931795684347, -1.540563162614319), 15),
]


@pytest.mark.parametrize("lane, s, d, w, ego_lane", MISSES)
def test_sound_within_stops_short_of_the_found_misses(lane, s, d, w, ego_lane):
    """Each found case is a real miss (the truth outside the clipped interval), and it lies
    farther from the ego lane than SOUND_WITHIN, which still covers the widest corridor a
    case reads (half a lane and half a body past the centre of the next lane)."""
    road, _ = intersection_road()
    c = _clipped(road, (lane, s, d, w), ego_lane)
    assert not c.lo - 1e-4 <= c.truth <= c.hi + 1e-4  # missed
    assert abs(c.truth) > SOUND_WITHIN
    width = max(ln.width for ln in road.lanes)
    assert width + 0.5 * (width + BarrierConfig().width) <= SOUND_WITHIN


def _miss(road, rng) -> tuple[float, float]:
    """One random case of the soundness property: (|true offset| [m], how far the truth lies
    outside the clipped interval [m], <= 0 inside), or (nan, 0) when the truth is outside the
    error box's projection (nothing is claimed there)."""
    lane, ego_lane = int(rng.integers(len(road.lanes))), int(rng.integers(len(road.lanes)))
    s = min(rng.uniform(0.0, 150.0), road.lanes[lane].length)
    c = _clipped(road, (lane, s, rng.uniform(-2.0, 2.0), rng.uniform(-5.5, 5.5, 2)), ego_lane)
    if not c.in_box:
        return np.nan, 0.0
    return abs(c.truth), max(c.lo - c.truth, c.truth - c.hi)


@pytest.mark.slow
def test_a_million_random_cases_miss_nothing_within_sound_within():
    """The search behind SOUND_WITHIN, one of its seeds: no miss within it (negative control:
    the same search does find misses farther out, so it can see one)."""
    road, _ = intersection_road()
    rng = np.random.default_rng(3)
    found = [_miss(road, rng) for _ in range(1_000_000)]
    misses = [far for far, out in found if out > 1e-6]
    assert misses and min(misses) > SOUND_WITHIN, sorted(misses)[:5]
