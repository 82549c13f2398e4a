"""The CAV-CAV crossing order of the coordinated action set (:mod:`safe_rmm.control.order`):
one consistent pairwise order for every combination of intents, the index rule when the levels
are equal, and the same decision from both CAVs of a crossing pair in the neighbour selection.
"""

import itertools

import numpy as np
from conftest import intersection_road
from hypothesis import given, settings
from hypothesis import strategies as st

from safe_rmm.control.barrier_config import CROSSING, BarrierConfig
from safe_rmm.control.commitment import committed_lanes
from safe_rmm.control.neighbours import select
from safe_rmm.control.order import as_yielder, goes_first, may_gain, ranks
from safe_rmm.control.selection_inputs import EgoView, Seen, SelectContext
from safe_rmm.sim.dynamics import VehicleConfig
from safe_rmm.sim.road import project_points
from safe_rmm.sim.world import CAV, HDV


def _check_order(levels, kinds=None):
    """Antisymmetric, total and transitive over the CAVs; equal levels: the index rule."""
    n = len(levels)
    cav = np.arange(n) if kinds is None else np.flatnonzero(np.asarray(kinds) == CAV)
    rank = ranks(n, cav, np.asarray(levels)[cav])
    for i, j in itertools.permutations(cav, 2):
        assert goes_first(i, j, rank) != goes_first(j, i, rank)  # never both, never neither
        if rank[i] == rank[j]:
            assert goes_first(i, j, rank) == (i < j)
        for k in cav:
            if k not in (i, j) and goes_first(i, j, rank) and goes_first(j, k, rank):
                assert goes_first(i, k, rank)


def test_order_is_consistent_for_every_intent_combination_small():
    for n in range(2, 5):
        for levels in range(2, 4):
            for combo in itertools.product(range(levels), repeat=n):
                _check_order(combo)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 7), st.sampled_from([CAV, HDV])), min_size=2, max_size=12))
def test_order_is_consistent_beyond(vehicles):
    _check_order([q for q, _ in vehicles], [k for _, k in vehicles])


def test_all_go_is_the_index_rule():
    rank = ranks(6, np.arange(6), np.zeros(6))
    for i, j in itertools.permutations(range(6), 2):
        assert goes_first(i, j, rank) == goes_first(i, j, None) == (i < j)
    assert not any(may_gain(rank, i, np.arange(6)) for i in range(6))


def test_yielder_goes_after_everyone_above_its_level():
    rank = ranks(4, np.arange(4), np.array([1, 0, 1, 0]))
    y = as_yielder(rank, 1, 2)
    assert y[1] == 1 and rank[1] == 0  # a copy
    assert goes_first(0, 1, y) and not goes_first(1, 0, y)
    assert may_gain(rank, 1, np.arange(4)) and not may_gain(y, 1, np.arange(4))


ROAD, INDEX = intersection_road()
BC, VC = BarrierConfig(epsilon=0.0), VehicleConfig()


def _pair_scene(s0, s1, v0=6.0, v1=6.0):
    """CAV 0 on S0-straight, CAV 1 on W0-straight (crossing), at arc lengths s0, s1."""
    lanes = [INDEX[("S", 0, "straight")], INDEX[("W", 0, "straight")]]
    state = np.zeros((2, 4))
    for k, (ln, s, v) in enumerate(zip(lanes, (s0, s1), (v0, v1), strict=True)):
        lane = ROAD.lanes[ln]
        h = float(lane.heading(s))
        state[k, :2], state[k, 2], state[k, 3] = lane.position(s), h, v
    others = np.concatenate(
        [state[:, :2], state[:, 3:4] * np.stack([np.cos(state[:, 2]), np.sin(state[:, 2])], 1)], 1
    )
    return lanes, state, others


def _constrains(k, lanes, state, others, rank):
    """True when CAV k holds a crossing constraint on the other CAV."""
    s = [
        float(
            project_points(state[q : q + 1, :2], ROAD.lanes[ln].points, ROAD.lanes[ln].cum_s)[0][0]
        )
        for q, ln in enumerate(lanes)
    ]
    commits = {
        q: committed_lanes(ROAD, lanes[q], s[q], float(state[q, 3]), BC, VC) for q in range(2)
    }
    sel = select(
        EgoView(np.r_[state[k], 0.0, 0.0], k, lanes[k], s[k], 0.0, False),
        Seen(others, np.array([CAV, CAV]), commits, None, rank),
        SelectContext(ROAD, BC, VC),
    )
    return any(nb.index == 1 - k and nb.case == CROSSING for nb in sel.neighbours)


def test_exactly_one_of_a_crossing_pair_yields_for_every_intent_pair():
    lanes, state, others = _pair_scene(50.0, 50.0)
    for q0, q1 in itertools.product(range(2), repeat=2):
        rank = ranks(2, np.arange(2), np.array([q0, q1]))
        c0 = _constrains(0, lanes, state, others, rank)
        c1 = _constrains(1, lanes, state, others, rank)
        assert c0 != c1, (q0, q1)
        assert c1 == goes_first(0, 1, rank)  # the second one yields
    # the index rule: CAV 1 yields
    assert _constrains(1, lanes, state, others, None)
    assert not _constrains(0, lanes, state, others, None)


def test_recording_logs_the_questions_answered_from_levels_only():
    from safe_rmm.control.order import recording

    rank = ranks(3, np.arange(3), np.array([2, 0, 1]))
    with recording() as log:
        assert goes_first(1, 0, rank) and not goes_first(0, 2, rank)
        goes_first(0, 1, None)  # the index rule: no levels read
        assert may_gain(rank, 1, np.arange(3))  # a shortcut, not an order question
    assert log == {(1, 0, 0, 2), (0, 2, 2, 1)}
    goes_first(1, 2, rank)  # outside: nothing recorded
    assert len(log) == 2
