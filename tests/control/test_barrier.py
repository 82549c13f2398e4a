"""The ellipse barrier: Lie derivatives, robust forms, coverage of the bodies, case selection
(the config and its validator: test_barrier_config.py)."""

from __future__ import annotations

import numpy as np
import pytest

from safe_rmm.control.barrier import ellipse, lie_derivatives, robust_cbf_condition, worst_barrier
from safe_rmm.control.barrier_config import (
    CROSSING,
    LANE_FRONT,
    LANE_REAR,
    LIPSCHITZ,
    PRECEDING,
    VERTEX,
    BarrierConfig,
)
from safe_rmm.control.neighbours import select
from safe_rmm.control.selection_inputs import EgoView, Seen, SelectContext
from safe_rmm.sim.collision import rect_overlap
from safe_rmm.sim.dynamics import VehicleConfig, bicycle_xdot
from tests.control.conftest import highway_road, intersection_road

CFG = BarrierConfig()
VC = VehicleConfig()


@pytest.mark.parametrize("theta", [0.0, 0.7, np.pi / 2])
def test_lie_derivatives_match_finite_differences(theta):
    rng = np.random.default_rng(0)
    case = CFG.crossing
    for _ in range(50):
        x = np.array([*rng.uniform(-10, 10, 2), rng.uniform(-np.pi, np.pi), rng.uniform(0, 15)])
        p, vj, u = rng.uniform(-10, 10, 2), rng.uniform(-8, 8, 2), rng.uniform(-3, 3, 2)
        lf, lg = lie_derivatives(x, p, vj, theta, case, VC.wheelbase)
        h = 1e-6
        xd = bicycle_xdot(x, u, VC.wheelbase)
        fd = (ellipse(x + h * xd, p + h * vj, theta, case) - ellipse(x, p, theta, case)) / h
        assert lf + lg @ u == pytest.approx(fd, rel=1e-4, abs=1e-6)


def _box_samples(rng, centre, half, n=4000):
    corners = np.array(np.meshgrid(*[[-1, 1]] * len(half))).reshape(len(half), -1).T
    pts = np.vstack([rng.uniform(-1, 1, (n, len(half))), corners])
    return centre + pts * half


def test_vertex_barrier_is_the_minimum_over_the_box():
    rng = np.random.default_rng(1)
    for _ in range(40):
        r = rng.uniform(-15, 15, 2)
        lo = rng.uniform(-15, 15, 2)
        hi = lo + rng.uniform(0, 8, 2)
        v, a, b, v0 = rng.uniform(0, 12), 1.0, 0.8, 6.0
        got = worst_barrier(r[0], r[1], v, lo[0], hi[0], lo[1], hi[1], a, b, v0, -1.0, VERTEX)[0]
        pts = _box_samples(rng, (lo + hi) / 2, (hi - lo) / 2)
        s = v + v0
        vals = (r[0] - pts[:, 0]) ** 2 / (a * s) ** 2 + (r[1] - pts[:, 1]) ** 2 / (b * s) ** 2 - 1
        assert got <= vals.min() + 1e-12
        inside = np.clip(r, lo, hi)  # the exact minimiser is in the box
        exact = ((r - inside) ** 2 / (np.array([a, b]) * s) ** 2).sum() - 1
        assert got == pytest.approx(exact, abs=1e-12)
        lip = worst_barrier(r[0], r[1], v, lo[0], hi[0], lo[1], hi[1], a, b, v0, -1.0, LIPSCHITZ)
        assert lip[0] <= got + 1e-12


@pytest.mark.parametrize("mode", ["vertex", "lipschitz"])
def test_robust_cbf_condition_bounds_every_true_state(mode):
    rng = np.random.default_rng(2)
    eps = np.array([2.0, 1.5, 1.0, 2.0])
    for _ in range(30):
        x = np.array([0.0, 0.0, rng.uniform(-0.3, 0.3), rng.uniform(0, 12)])
        z = np.array([*rng.uniform(-15, 15, 2), *rng.uniform(-6, 6, 2)])
        u = rng.uniform([-5, -0.3], [3, 0.3])
        got = robust_cbf_condition(x, u, z, eps, 0.0, CFG.crossing, 2.0, mode)
        w = _box_samples(rng, np.zeros(4), eps)
        lf, lg = lie_derivatives(
            x[None], z[None, :2] - w[:, :2], z[None, 2:] - w[:, 2:], 0.0, CFG.crossing, VC.wheelbase
        )
        vals = lf + lg @ u + 2.0 * ellipse(x[None], z[None, :2] - w[:, :2], 0.0, CFG.crossing)
        assert got <= vals.min() + 1e-9
        if mode == "vertex":  # exact on a frame-aligned box: dense samples approach it
            assert got >= vals.min() - 0.05 * (1 + abs(vals.min()))


@pytest.mark.parametrize("name", ["preceding", "lane_change", "crossing"])
def test_nonnegative_barrier_means_disjoint_rectangles(name):
    rng = np.random.default_rng(3)
    case = getattr(CFG, name)
    hits = 0
    for _ in range(20000):
        theta = rng.uniform(-np.pi, np.pi)
        v = rng.choice([0.0, rng.uniform(0, 20)])
        pi = theta + rng.uniform(-1, 1) * case.ego_heading_max
        pj = theta + rng.uniform(-1, 1) * case.other_heading_max
        xj = rng.uniform(-1, 1, 2) * 3.0 * case.v0 * max(case.a, case.b)
        x = np.array([0.0, 0.0, pi, v])
        if ellipse(x, xj, theta, case) < 0:
            continue
        hits += 1
        assert not rect_overlap(
            0.0, 0.0, pi, VC.length, VC.width, xj[0], xj[1], pj, VC.length, VC.width
        )
    assert hits > 1000


def _highway_scene(others, ego=(0.0, 3.75, 10.0), lane=1, changing=False, d=0.0):
    road = highway_road()
    z = np.array([[ego[0], ego[1], ego[2], 0.0]] + [list(o) for o in others], dtype=float)
    ego_state = np.array([ego[0], ego[1], 0.0, ego[2], 0.0, 0.0])
    kind = np.array([0] + [1] * len(others))
    s = ego[0] + 50.0
    return ego_state, z, kind, road, s, lane, changing, d


def _select(scene, cfg=CFG):
    ego, z, kind, road, s, lane, changing, d = scene
    return select(
        EgoView(ego, 0, lane, s, d, changing), Seen(z, kind), SelectContext(road, cfg, VC)
    )


def test_case_i_picks_nearest_ahead_in_lane_only():
    cfg0 = CFG.model_copy(update={"epsilon": (0.0,) * 4})
    sc = _highway_scene(
        [(20, 3.75, 8, 0), (40, 3.75, 8, 0), (-15, 3.75, 8, 0), (10, 0.0, 8, 0), (15, 3.9, -8, 0)]
    )
    got = [(n.index, n.case) for n in _select(sc, cfg0).neighbours]
    assert got == [(1, PRECEDING)]  # 2 shielded, 3 behind, 4 other lane, 5 oncoming


def test_case_i_robust_includes_vehicles_that_may_be_in_lane():
    sc = _highway_scene([(20, 3.75, 8, 0), (12, 0.0, 8, 0), (12, 15.0, 8, 0)])
    got = sorted((n.index, n.case) for n in _select(sc).neighbours)
    assert got == [(1, PRECEDING), (2, PRECEDING)]  # 5.5 m of error: not 11.25 m away


def test_case_ii_front_and_rear_in_target_lane():
    cfg0 = CFG.model_copy(update={"epsilon": (0.0,) * 4})
    # ego just started a change into lane 2 (y = 7.5): it is at d = -3.75 on the new lane
    sc = _highway_scene(
        [(15, 7.5, 8, 0), (-10, 7.5, 9, 0), (-30, 7.5, 9, 0), (12, 3.75, 8, 0)],
        lane=2,
        changing=True,
        d=-3.75,
    )
    got = sorted((n.index, n.case) for n in _select(sc, cfg0).neighbours)
    assert got == [(1, LANE_FRONT), (2, LANE_REAR), (4, PRECEDING)]
    rear = [n for n in _select(sc, cfg0).neighbours if n.case == LANE_REAR][0]
    assert rear.fixed_speed == pytest.approx(9.0)


def _intersection_scene(ego_lane_name, ego_s, others, cfg=CFG, kind=None):
    road, index = intersection_road()
    names = {ln.name: ln.id for ln in road.lanes}
    lane = road.lanes[names[ego_lane_name]]
    xy = lane.position(ego_s)
    ego = np.array([xy[0], xy[1], lane.heading(ego_s), 8.0, 0.0, 0.0])
    z = [[xy[0], xy[1], 0, 0]]
    for name, s, v in others:
        ln = road.lanes[names[name]]
        h = float(ln.heading(s))
        z.append([*ln.position(s), v * np.cos(h), v * np.sin(h)])
    kind = np.array([0] + [1] * len(others)) if kind is None else kind
    view = EgoView(ego, 0, lane.id, ego_s, 0.0, False)
    return select(view, Seen(np.array(z), kind), SelectContext(road, cfg, VC)), road


def test_case_iii_crossing_vehicle_until_it_passes():
    cfg0 = CFG.model_copy(update={"epsilon": (0.0,) * 4})
    # S0-straight crosses E0/E1-straight near s = 90; an E runner approaching, one past
    sel, road = _intersection_scene(
        "S0-straight", 50.0, [("E0-straight", 70.0, 10.0), ("E1-straight", 110.0, 10.0)], cfg0
    )
    # the approaching runner's crossing ellipse (the one past it is dropped) and, since the ego
    # yields to a crossing HDV it cannot clear the zone ahead of, a virtual stop before the zone
    # (barrier.cross_yield; index -1)
    assert [(n.index, n.case) for n in sel.neighbours] == [(-1, PRECEDING), (1, CROSSING)]
    assert not sel.hurry
    off, _ = _intersection_scene(
        "S0-straight",
        50.0,
        [("E0-straight", 70.0, 10.0), ("E1-straight", 110.0, 10.0)],
        cfg0.model_copy(update={"cross_yield": False}),
    )
    assert [(n.index, n.case) for n in off.neighbours] == [(1, CROSSING)]


def test_case_iii_committed_ego_hurries_instead_of_braking():
    cfg0 = CFG.model_copy(update={"epsilon": (0.0,) * 4})
    sel, _ = _intersection_scene("S0-straight", 86.0, [("E0-straight", 70.0, 10.0)], cfg0)
    assert sel.neighbours == [] and sel.hurry


def test_case_iii_cav_priority_by_index():
    cfg0 = CFG.model_copy(update={"epsilon": (0.0,) * 4})
    kind = np.array([0, 0])
    sel, _ = _intersection_scene("S0-straight", 50.0, [("E0-straight", 70.0, 8.0)], cfg0, kind)
    assert sel.neighbours == []  # world index 1 > 0: the ego goes first, CAV 1 yields


def test_held_lane_change_constrains_the_lane_the_ego_is_in():
    """A change the controller holds at the old centre (world lane already the new one, d = w):
    the corridor is where the ego is, not the new lane alongside it."""
    cfg0 = CFG.model_copy(update={"epsilon": (0.0,) * 4})
    # ego physically in lane 1 (y = 3.75), re-targeted to lane 0 (y = 0): d = +3.75 on lane 0
    sc = _highway_scene([(3.0, 0.0, 8, 0), (20.0, 3.75, 8, 0)], lane=0, d=3.75)
    held = sorted((n.index, n.case) for n in _select(sc, cfg0).neighbours)
    assert held == [(2, PRECEDING)]  # the car beside it in lane 0 is not in its path
    moving = _highway_scene([(3.0, 0.0, 8, 0), (20.0, 3.75, 8, 0)], lane=0, changing=True, d=3.75)
    assert (1, LANE_FRONT) in [(n.index, n.case) for n in _select(moving, cfg0).neighbours]
