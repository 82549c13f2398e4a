"""The robust MPC under the coordinated action set: the intent order and its certification.

Two or three CAVs on crossing lanes of the paper's intersection, their true states handed to
the controller (no perception error), one control tick. A *go* that reorders the index rule is
refused when the claimant's worst-case crossing barrier on the CAV it would pass is negative,
and a refused go drives exactly like the index rule (two CAVs) / keeps every constraint of the
index rule (three): never a smaller true barrier than the index rule on the same scene.
"""

import numpy as np
from conftest import crossing_scene, crossing_world, intersection_road
from hypothesis import example, given, settings
from hypothesis import strategies as st

from safe_rmm.control.barrier_config import BarrierConfig
from safe_rmm.control.mpc import RobustMpcCbf
from safe_rmm.control.order import ranks
from safe_rmm.eval.metrics import true_min_barrier

ROAD, INDEX = intersection_road()
LANES = [INDEX[("S", 0, "straight")], INDEX[("W", 0, "straight")], INDEX[("N", 0, "left")]]


def _world(s, v):
    return crossing_world(LANES, s, v)


def _tick(s, v, intent):
    """(results, true min barrier after one tick under the order in force)."""
    w = _world(s, v)
    ctrl = RobustMpcCbf(barrier=BarrierConfig())
    ctrl.reset(len(s))
    res = ctrl.control(crossing_scene(w, intent))
    w.step(np.array([r.u for r in res]), 0.05)
    rank = None if intent is None else ranks(len(s), w.cav_idx, np.asarray(intent))
    for k, r in enumerate(res):
        if r.info.get("intent") == "refused":
            rank[w.cav_idx[k]] = 1
    return res, true_min_barrier(w, BarrierConfig(), rank)


def test_all_go_drives_like_the_index_rule():
    res_i, b_i = _tick([60.0, 62.0], [6.0, 6.0], None)
    res_c, b_c = _tick([60.0, 62.0], [6.0, 6.0], [0, 0])
    for a, b in zip(res_i, res_c, strict=True):
        np.testing.assert_array_equal(a.u, b.u)
        assert b.info["intent"] == "go"
    assert b_i == b_c


def test_a_go_far_from_the_conflict_is_certified_and_reorders():
    res, _ = _tick([30.0, 30.0], [6.0, 6.0], [1, 0])  # CAV 1 claims go over CAV 0
    assert res[1].info["intent"] == "go" and res[0].info["intent"] == "yield"


def test_a_go_inside_the_crossing_ellipse_is_refused():
    res, _ = _tick([80.0, 84.0], [1.0, 1.0], [1, 0])  # 1 constrained on 0 at b < 0
    assert res[1].info["intent"] == "refused"


REFUSED = [
    (80.0, 84.0, 1.0, 1.0),
    (80.0, 88.0, 1.0, 1.0),
    (80.0, 80.0, 4.0, 4.0),
    (80.0, 84.0, 0.3, 3.0),
]


def test_the_refused_examples_are_refused():
    for s0, s1, v0, v1 in REFUSED:
        assert _tick([s0, s1], [v0, v1], [1, 0])[0][1].info["intent"] == "refused"


@settings(max_examples=25, deadline=None)
@given(st.floats(60.0, 90.0), st.floats(60.0, 90.0), st.floats(0.0, 9.0), st.floats(0.0, 9.0))
@example(*REFUSED[0])
@example(*REFUSED[1])
@example(*REFUSED[2])
@example(*REFUSED[3])
def test_a_refused_go_never_lowers_the_true_barrier(s0, s1, v0, v1):
    res_c, b_c = _tick([s0, s1], [v0, v1], [1, 0])
    if res_c[1].info["intent"] != "refused":
        return
    res_i, b_i = _tick([s0, s1], [v0, v1], None)
    np.testing.assert_array_equal(res_c[1].u, res_i[1].u)  # it yields as the index rule does
    assert b_c >= b_i - 1e-12


def _closed_loop(s, v, intent, seconds, eps, seed):
    """Two CAVs crossing under the robust MPC with perception error at the vertices of the
    box; returns (collisions, min true barrier under the order in force, fallback ticks)."""
    w = _world(s, v)
    ctrl = RobustMpcCbf(barrier=BarrierConfig())
    ctrl.reset(len(s))
    rng = np.random.default_rng(seed)
    level = np.array(intent)
    min_b, fallbacks = np.inf, 0
    for _ in range(int(round(seconds / 0.05))):
        sc = crossing_scene(w, None if intent is None else level)
        err = rng.choice([-eps, eps], size=sc.others.shape)
        for k, i in enumerate(w.cav_idx):
            err[k, i] = 0.0
        sc.others = sc.others + err
        res = ctrl.control(sc)
        fallbacks += sum(r.fallback for r in res)
        if intent is not None:
            level = np.where([r.info.get("intent") == "refused" for r in res], 1, level)
        w.step(np.array([r.u for r in res]), 0.05)
        rank = None if intent is None else ranks(len(s), w.cav_idx, level)
        min_b = min(min_b, true_min_barrier(w, BarrierConfig(), rank))
    return list(w.collisions), min_b, fallbacks


@settings(max_examples=8, deadline=None)
@given(
    st.floats(55.0, 80.0),
    st.floats(55.0, 80.0),
    st.floats(2.0, 8.0),
    st.floats(2.0, 8.0),
    st.sampled_from([[1, 0], [0, 1], [0, 0], [1, 1]]),
    st.integers(0, 2**31),
)
def test_invariance_under_the_coordinated_order(s0, s1, v0, v1, intent, seed):
    """No contact for any intent pair, and the true barrier stays >= 0 unless a fallback was
    flagged (the criterion of test_invariance); starts with both barriers >= 0."""
    w = _world([s0, s1], [v0, v1])
    if true_min_barrier(w, BarrierConfig(), ranks(2, w.cav_idx, np.array(intent))) < 0.05:
        return
    eps = BarrierConfig().epsilon[0]
    hits, min_b, fallbacks = _closed_loop([s0, s1], [v0, v1], intent, 4.0, eps, seed)
    assert not hits
    assert min_b >= 0.0 or fallbacks > 0
