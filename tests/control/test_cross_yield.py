"""Yielding at a crossing (``BarrierConfig.cross_yield``): a CAV that yields to a crossing HDV
it cannot clear the zone ahead of stops before the zone while it still can, and the zone begins
where the bodies' geometry says (:func:`safe_rmm.control.zones.zone_entry`), not at
``s_e - clr``.

Found by issue 18's ``adv_ctrl`` sweep (intersection, keep_lane_max, seed 18, episode seed
2022660619): CAV 1 (S0-left) kept the crossing ellipse of a runner (W0-straight) until it could
neither stop before the zone nor clear it ahead of the runner; the fallback stopped it inside
the zone, where the runner hit it at 4.6 s. A merge already had its "stop before the zone unless
you can go first" rule; a crossing had none, and on the shallow left-turn crossings ``s_e - clr``
lies inside the zone (a body there touches a body on the other lane).
"""

import numpy as np
import pytest
from conftest import intersection_road

from safe_rmm.control.barrier_config import CROSSING, BarrierConfig
from safe_rmm.control.commitment import committed_lanes, stop_distance
from safe_rmm.control.crossings import zone_edge
from safe_rmm.control.neighbours import select
from safe_rmm.control.road_conflicts import lane_conflicts
from safe_rmm.control.selection_inputs import Conflict, EgoView, Seen, SelectContext
from safe_rmm.control.zones import zone_entry
from safe_rmm.sim.collision import overlaps
from safe_rmm.sim.dynamics import VehicleConfig
from safe_rmm.sim.world import CAV, HDV

ROAD, INDEX = intersection_road()
EGO, RUNNER = INDEX[("S", 0, "left")], INDEX[("W", 0, "straight")]
BC, VC = BarrierConfig(), VehicleConfig()
CLR = 0.5 * (BC.length + BC.width) + BC.clearance
S_E, S_O = next((s_e, s_o) for o, s_e, s_o, _ in lane_conflicts(ROAD, EGO) if o == RUNNER)
EDGE = zone_edge(ROAD, EGO, Conflict(RUNNER, S_E, S_O, np.nan), BC)


def _touches(s: float, margin: float) -> bool:
    """Does a body centred at ``s`` on the ego lane (inflated by ``margin``) touch a body
    anywhere on the runner's lane (sampled every 5 cm)?"""
    ln, lo = ROAD.lanes[EGO], ROAD.lanes[RUNNER]
    so = np.arange(S_O - 40.0, S_O + 40.0, 0.05)
    (x, y), psi = ln.position(np.array([s]))[0], float(ln.heading(np.array([s]))[0])
    body = np.array([x, y, psi, BC.length + 2.0 * margin, BC.width + 2.0 * margin])
    po, ho = lo.position(so), lo.heading(so)
    return any(
        overlaps(body, np.array([po[k, 0], po[k, 1], ho[k], BC.length, BC.width]))
        for k in range(len(so))
    )


def test_the_shallow_crossing_begins_before_s_e_minus_clr():
    assert EDGE < S_E - CLR - 0.5
    assert _touches(S_E - CLR, 0.0)  # the old zone start is inside the zone
    assert not _touches(EDGE, 0.5 * BC.clearance)
    assert _touches(EDGE + 0.1, 0.5 * BC.clearance)  # the last free point (0.1 m steps)
    # without cross_yield the zone begins where it did
    off = BC.model_copy(update={"cross_yield": False})
    assert zone_edge(ROAD, EGO, Conflict(RUNNER, S_E, S_O, np.nan), off) == S_E - CLR


def test_zone_entry_never_lies_after_s_e_minus_clr_on_any_crossing():
    for lane in range(len(ROAD.lanes)):
        for c in lane_conflicts(ROAD, lane):
            o, s_e, s_o, wait = c
            if wait != wait:
                assert zone_edge(ROAD, lane, c, BC) <= s_e - CLR
                assert zone_entry(ROAD, lane, o, s_e, s_o, BC.length, BC.width, 0.0) <= s_e


def _selection(s_ego, v_ego, s_runner, v_runner=9.75, cfg=BC, runner_kind=HDV):
    state = np.zeros((2, 4))
    for k, (ln, s, v) in enumerate([(EGO, s_ego, v_ego), (RUNNER, s_runner, v_runner)]):
        lane = ROAD.lanes[ln]
        state[k] = (*lane.position(s), float(lane.heading(s)), v)
    others = np.c_[state[:, :2], state[:, 3:4] * np.c_[np.cos(state[:, 2]), np.sin(state[:, 2])]]
    cfg = cfg.model_copy(update={"epsilon": (0.0,) * 4})
    return select(
        EgoView(np.r_[state[0], 0.0, 0.0], 0, EGO, s_ego, 0.0, False),
        Seen(others, np.array([CAV, runner_kind]), {}),
        SelectContext(ROAD, cfg, VC),
    )


def _stops(sel) -> list[float]:
    """Arc lengths on the ego lane that the virtual stops hold the ego centre behind."""
    p = BC.preceding
    ln = ROAD.lanes[EGO]
    out = []
    for nb in sel.neighbours:
        if nb.virtual:
            s = ln.cum_s[np.argmin(np.linalg.norm(ln.points - nb.z[:2], axis=1))]
            out.append(float(s) - p.a * p.v0)
    return out


def test_a_yielder_that_cannot_go_first_stops_before_the_zone():
    s_ego, v_ego = EDGE - 15.0, 5.0  # can stop: 15 m > its stopping distance
    assert RUNNER not in committed_lanes(ROAD, EGO, s_ego, v_ego, BC, VC)
    sel = _selection(s_ego, v_ego, S_O - CLR - 15.0)  # runner 1.5 s from its zone
    stops = _stops(sel)
    assert len(stops) == 1 and abs(stops[0] - EDGE) < 0.3  # the lane's point spacing
    assert (1, CROSSING) in [(nb.index, nb.case) for nb in sel.neighbours]


def test_negative_control_without_cross_yield_only_the_ellipse_stays():
    off = BC.model_copy(update={"cross_yield": False})
    sel = _selection(EDGE - 15.0, 5.0, S_O - CLR - 15.0, cfg=off)
    assert _stops(sel) == []
    assert [(nb.index, nb.case) for nb in sel.neighbours] == [(1, CROSSING)]


def test_no_stop_when_it_can_go_first_cannot_stop_before_the_zone_or_the_other_is_a_cav():
    # the runner 5.1 s away: the ego clears the zone first (the ellipse stays), the zone of
    # the right turn the runner's box may take too with commit_spare to spare
    sel = _selection(EDGE - 15.0, 5.0, S_O - CLR - 50.0)
    assert _stops(sel) == [] and [(nb.index, nb.case) for nb in sel.neighbours] == [(1, CROSSING)]
    # it can no longer stop before the zone's geometric start (with commit_margin to spare):
    # no stop it cannot keep; a quarter metre earlier it gets one. Commitment (s_e - clr, the
    # V2V bit) is as it was: not yet committed either way
    v = 9.0
    last = EDGE - stop_distance(v, VC) - BC.commit_margin
    for s, n in ((last + 0.25, 0), (last - 0.25, 1)):
        assert RUNNER not in committed_lanes(ROAD, EGO, s, v, BC, VC)
        assert len(_stops(_selection(s, v, S_O - CLR - 15.0))) == n
    # a CAV: the CAV-CAV order decides (the ego is the lower index and goes first)
    assert _stops(_selection(EDGE - 15.0, 5.0, S_O - CLR - 15.0, runner_kind=CAV)) == []


@pytest.mark.slow
@pytest.mark.parametrize(
    "noise, seed, pair",
    [
        # issue 18's adv_ctrl sweep (seed 18, 50 episodes): CAV 1 (S0-left) and a runner,
        # HDV 4 (W0-straight), at 4.6 s; a shallow crossing, where s_e - clr is inside the zone
        ("adv_ctrl", 2022660619, (1, 4)),
        # random noise (err_v): CAV 2 (N1-straight) and a runner, HDV 3 (E1-straight), at
        # 4.19 s, 9.8 m/s; a right-angle crossing (the zone begins at s_e - clr)
        ("err_v", 1296988116, (2, 3)),
    ],
)
@pytest.mark.parametrize("cross_yield", [True, False])
def test_robust_mpc_yields_before_a_crossing_zone(noise, seed, pair, cross_yield):
    """From spawns inside the safe set (intersection, keep_lane_max), a CAV kept the crossing
    ellipse of a red-light runner (an HDV, which goes first unless the CAV can clear the zone
    ahead of it, :func:`~safe_rmm.control.commitment.cross_ahead_ok`) while it could still stop,
    until it could neither stop before the zone nor clear it ahead of the runner (the
    constraint kept); the fallback stopped it inside the zone and the runner hit it. A
    yielder now stops before the zone (its geometric start) unless it can clear it first
    (``cross_yield``; tests/control/test_cross_yield.py has the mechanism). Negative control:
    without it, the same collision."""
    from safe_rmm.eval.envspec import EnvSpec
    from safe_rmm.eval.episode import run_episode
    from safe_rmm.eval.policies import PolicySpec
    from safe_rmm.settings import load_config

    cfg = load_config("intersection", sets=[f"barrier.cross_yield={str(cross_yield).lower()}"])
    env = EnvSpec(cfg, noise, "robust_mpc")()
    rec = run_episode(env, PolicySpec("scripted", "keep_lane_max")(env), seed)
    if cross_yield:
        assert not rec.collided, rec.collisions
    else:
        assert [tuple(c[:2]) for c in rec.collisions] == [pair]
