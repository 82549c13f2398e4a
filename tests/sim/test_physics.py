"""The truth model's control tick (``safe_rmm.sim.physics``): the substep collision detection of
``advance``, the truth model on scalars, and ``tick``'s crash braking and geometry."""

from __future__ import annotations

import numpy as np
import pytest

from safe_rmm.sim.collision import overlap_matrix, rect_overlap
from safe_rmm.sim.dynamics import VehicleConfig, truth_substep
from safe_rmm.sim.physics import advance, kinematics, tick
from safe_rmm.sim.road import Lane, Road

L, W = 4.5, 1.8


def hit(a, b) -> bool:
    return bool(rect_overlap(*a, *b))


SPEED = 30.0
TICK, SUB = 0.05, 0.01


def crossing_state(lead: float, offset: float) -> np.ndarray:
    """Vehicle 0 drives +x on y = 0 from x = -lead; vehicle 1 drives +y on x = 0 from
    y = -lead - offset. Both axis aligned, so they overlap iff the relative position
    (-u, u - offset), u = 30 t - lead, lies in the 6.3 m x 6.3 m box: u in
    [offset - 3.15, 3.15]."""
    return np.array(
        [[-lead, 0.0, 0.0, SPEED, 0.0, 0.0], [0.0, -lead - offset, np.pi / 2, SPEED, 0.0, 0.0]]
    )


def positions_at(t: float, lead: float, offset: float) -> np.ndarray:
    st_ = crossing_state(lead, offset)
    st_[0, 0] += SPEED * t
    st_[1, 1] += SPEED * t
    return st_


def run_advance(state, duration, tick=TICK, sub=SUB, cfg=None):
    cfg = cfg or VehicleConfig(v_max=40.0)
    n = len(state)
    length, width = np.full(n, cfg.length), np.full(n, cfg.width)
    touching = np.zeros((n, n), dtype=np.bool_)
    cmds = np.zeros((n, 2))
    events, t = [], 0.0
    n_sub = int(round(tick / sub))
    for _ in range(int(round(duration / tick))):
        rows = advance(state, cmds, cfg.truth_params(), sub, n_sub, length, width, touching, t)
        events.extend(rows.tolist())
        t += tick
    return events, touching


def test_fast_crossing_caught_between_control_ticks():
    lead, offset = 10.0, 5.7
    half = 0.5 * (L + W)
    t_in, t_out = (lead + offset - half) / SPEED, (lead + half) / SPEED
    assert 0 < t_out - t_in < TICK
    # sanity: a checker that only looked at control ticks would miss this collision
    ticks = np.arange(0.0, 1.0 + 1e-9, TICK)
    length, width = np.full(2, L), np.full(2, W)
    assert not any(
        overlap_matrix(positions_at(t, lead, offset), length, width).any() for t in ticks
    )
    assert any(
        overlap_matrix(positions_at(t, lead, offset), length, width).any()
        for t in np.arange(0.0, 1.0, SUB)
    )
    events, touching = run_advance(crossing_state(lead, offset), 1.0)
    assert len(events) == 1
    i, j, t, rel = events[0]
    assert (i, j) == (0, 1)
    assert t_in - 1e-9 <= t <= t_in + SUB + 1e-9  # the first substep inside the overlap window
    assert rel == pytest.approx(SPEED * np.sqrt(2))
    assert not touching[0, 1]  # they have separated again by the end


def test_collision_onset_recorded_once():
    """Vehicle 1 drives through a stopped vehicle 0 (no crash handling inside ``advance``):
    the overlap lasts many substeps and ticks, but there is one onset."""
    state = np.array([[0.0, 0.0, 0.0, 0.0, 0.0, 0.0], [-10.0, 0.5, 0.0, 5.0, 0.0, 0.0]])
    events, _ = run_advance(state, 4.0)
    assert len(events) == 1
    i, j, t, rel = events[0]
    assert (i, j) == (0, 1)
    assert t == pytest.approx((10.0 - L) / 5.0, abs=SUB + 1e-9)
    assert rel == pytest.approx(5.0)


def test_new_onset_after_separation_and_several_pairs():
    """A fast vehicle passes through two stopped ones in turn: one onset per pair."""
    state = np.array(
        [
            [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            [20.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            [-10.0, 0.0, 0.0, 10.0, 0.0, 0.0],
        ]
    )
    events, _ = run_advance(state, 4.0)
    pairs = [(int(e[0]), int(e[1])) for e in events]
    assert pairs == [(0, 2), (1, 2)]
    assert events[0][2] < events[1][2]
    # a pair that separates and meets again counts twice: vehicle 0 drives two laps of a
    # 10 m circle through vehicle 1, stopped on the far side
    cfg = VehicleConfig(v_max=40.0, accel_lag=0.0, steer_lag=0.0, steer_rate_max=1e9)
    r = cfg.wheelbase / 0.2  # 10 m turning radius
    state = np.array(
        [[0.0, 0.0, 0.0, 10.0, 0.0, 0.2], [0.0, 2 * r, np.pi / 2, 0.0, 0.0, 0.0]]
    )  # stopped on the far side
    n = 2
    length, width = np.full(n, cfg.length), np.full(n, cfg.width)
    touching = np.zeros((n, n), dtype=np.bool_)
    cmds = np.array([[0.0, 0.2], [0.0, 0.0]])
    lap = 2 * np.pi * r / 10.0
    rows = advance(
        state,
        cmds,
        cfg.truth_params(),
        SUB,
        int(round(2 * lap / SUB)) + 10,
        length,
        width,
        touching,
        0.0,
    )
    assert len(rows) == 2
    assert rows[1, 2] - rows[0, 2] == pytest.approx(lap, abs=2 * SUB)


def test_advance_without_collisions_returns_empty():
    state = np.array([[0.0, 0.0, 0.0, 10.0, 0.0, 0.0], [0.0, 3.75, 0.0, 10.0, 0.0, 0.0]])
    events, touching = run_advance(state, 2.0)
    assert events == []
    assert not touching.any()


def test_advance_agrees_with_rect_overlap():
    """``advance`` reports an onset for exactly the pairs ``rect_overlap`` calls overlapping
    (stationary vehicles, one substep), corner contacts included."""
    rng = np.random.default_rng(3)
    cfg = VehicleConfig()
    for _ in range(300):
        psi = rng.uniform(-np.pi, np.pi)
        c, s = np.cos(psi), np.sin(psi)
        off = np.array([c * L - s * W, s * L + c * W]) * rng.choice([1.0, 1.002, 0.9])
        state = np.array([[0.0, 0.0, psi, 0, 0, 0], [off[0], off[1], psi, 0, 0, 0]])
        expected = hit(state[0, :3].tolist() + [L, W], state[1, :3].tolist() + [L, W])
        rows = advance(
            state,
            np.zeros((2, 2)),
            cfg.truth_params(),
            SUB,
            1,
            np.full(2, L),
            np.full(2, W),
            np.zeros((2, 2), dtype=np.bool_),
            0.0,
        )
        assert len(rows) == int(expected)


def test_substep_loop_equals_truth_substep_per_vehicle():
    """advance_into runs the truth model on scalars; the per-vehicle public kernel agrees."""
    rng = np.random.default_rng(1)
    params = VehicleConfig().truth_params()
    n = 5
    state = np.column_stack(
        [
            rng.uniform(0, 200, n),
            rng.uniform(0, 200, n),
            rng.uniform(-3, 3, n),
            rng.uniform(0, 20, n),
            rng.uniform(-5, 3, n),
            rng.uniform(-0.5, 0.5, n),
        ]
    )
    cmds = np.column_stack([rng.uniform(-6, 4, n), rng.uniform(-0.7, 0.7, n)])
    ref = state.copy()
    sizes = np.full(n, 0.1)  # tiny bodies far apart: no collisions
    advance(state, cmds, params, 0.01, 25, sizes, sizes, np.zeros((n, n), dtype=np.bool_), 0.0)
    for _ in range(25):
        for i in range(n):
            truth_substep(ref, i, cmds[i, 0], cmds[i, 1], params, 0.01)
    assert state.tobytes() == ref.tobytes()


# ------------------------------------------------------------------ tick (one control tick)
def _straight_road() -> Road:
    """One straight 200 m lane along +x (y = 0), 3.5 m wide."""
    return Road((Lane(0, np.array([[0.0, 0.0], [200.0, 0.0]]), 3.5, 15.0),))


def _tick(state, cmds, crashed, road, events, k=0, duration=0.1, n_sub=10):
    n, cfg = len(state), VehicleConfig()
    return tick(
        state,
        np.zeros(n, dtype=np.int64),
        cmds,
        crashed,
        np.zeros((n, n), dtype=np.bool_),
        np.full(n, cfg.length),
        np.full(n, cfg.width),
        cfg.truth_params(),
        cfg.a_min,
        0.0,
        duration,
        n_sub,
        road.pts,
        road.cum,
        road.offsets,
        3.5,
        events,
        k,
    )


def test_tick_brakes_crashed_vehicles_and_marks_new_onsets():
    """A crashed vehicle's command is overwritten by (a_min, 0); the others keep theirs. A rear
    vehicle driving into a stopped one marks both crashed, its onset written from row k on."""
    road, a_min = _straight_road(), VehicleConfig().a_min
    state = np.array(
        [[20.0, 0.0, 0.0, 0.0, 0.0, 0.0], [15.0, 0.0, 0.0, 15.0, 0.0, 0.0]]
        + [[100.0, 0.0, 0.0, 10.0, 0.0, 0.0]]
    )
    cmds = np.array([[1.0, 0.1], [0.0, 0.0], [0.5, 0.0]])
    crashed = np.array([False, False, True])
    events = np.full((20, 4), -1.0)
    k_end, s, d, heading, leader, gap = _tick(state, cmds, crashed, road, events, k=3)
    assert cmds[2].tolist() == [a_min, 0.0]  # crashed before: braking, no steering
    assert cmds[0].tolist() == [1.0, 0.1] and cmds[1].tolist() == [0.0, 0.0]
    assert k_end == 4 and events[:3].tolist() == [[-1.0] * 4] * 3  # rows before k untouched
    assert events[3, :2].tolist() == [0.0, 1.0] and 0.0 < events[3, 2] <= 0.1
    assert crashed.tolist() == [True, True, True]
    # the geometry returned is that of the new state
    np.testing.assert_allclose(s, state[:, 0])
    np.testing.assert_allclose(d, state[:, 1], atol=1e-12)
    assert leader.tolist() == [2, 0, -1]


def test_tick_without_contact_leaves_crashed_and_events_alone():
    """Negative control: the same scene with the rear vehicle 30 m back records nothing."""
    road = _straight_road()
    state = np.array([[50.0, 0.0, 0.0, 0.0, 0.0, 0.0], [20.0, 0.0, 0.0, 15.0, 0.0, 0.0]])
    crashed = np.zeros(2, dtype=bool)
    events = np.full((20, 4), -1.0)
    k_end, s, *_ = _tick(state, np.zeros((2, 2)), crashed, road, events)
    assert k_end == 0 and not crashed.any() and (events == -1.0).all()
    assert s[1] > 20.0  # it moved


def test_kinematics_are_the_cartesian_velocity():
    state = np.array(
        [[1.0, 2.0, np.pi / 6, 10.0, 0.3, 0.0], [-4.0, 5.0, -np.pi / 2, 3.0, 0.0, 0.1]]
    )
    out = kinematics(state)
    np.testing.assert_array_equal(out[:, :2], state[:, :2])
    np.testing.assert_allclose(out[:, 2], state[:, 3] * np.cos(state[:, 2]))
    np.testing.assert_allclose(out[:, 3], state[:, 3] * np.sin(state[:, 2]))
