"""The commit bit in the CAV-CAV crossing order (:func:`safe_rmm.control.order.crosses_first`):
a CAV committed to the other's lane goes first unless the other is committed too; then, as
when neither is, the priority order (index rule, or the coordinated intents) decides. For two
CAVs on crossing lanes exactly one keeps the other's crossing constraint, in every combination.

Before (main at 2aeaeb2), a CAV kept a CAV's constraint whenever the other was committed or
came first, unless it could itself clear the zone ahead of it (``cross_ahead_ok``): a committed
higher-index CAV that could not yielded to the lower index, which yielded to its commit bit, and
two committed CAVs did the same; neither went. Latent on main; found by issue 18's A/B with the
commitment moved earlier (intersection, adv_ctrl, keep_lane_max, episode seed 889305683: CAV 1
S0-left committed to CAV 0's N0-straight while crawling at the zone, success 1.0 -> 0.0); the
closed-loop test below moves it earlier with ``commit_margin``.
"""

import itertools

import numpy as np
import pytest
from conftest import intersection_road

import safe_rmm.control.crossings as crossings
from safe_rmm.control.barrier import CROSSING, BarrierConfig
from safe_rmm.control.crossings import committed_lanes, cross_ahead_ok, lane_conflicts
from safe_rmm.control.neighbours import select
from safe_rmm.control.order import crosses_first, goes_first, ranks, recording
from safe_rmm.env.perception import CENTRED
from safe_rmm.sim.dynamics import VehicleConfig
from safe_rmm.sim.world import CAV

ROAD, INDEX = intersection_road()
BC, VC = BarrierConfig(epsilon=0.0), VehicleConfig()
CLR = 0.5 * (BC.length + BC.width) + BC.clearance
PAIRS = [
    (INDEX[("S", 0, "straight")], INDEX[("W", 0, "straight")]),
    (INDEX[("N", 0, "straight")], INDEX[("S", 0, "left")]),  # the episode's pair
]
# (metres before the zone's start s_e - clr, speed [m/s]): free near, free far, a committed
# crawler, committed at speed
STATES = {"free": (6.0, 6.0), "far": (20.0, 6.0), "crawl": (1.0, 1.5), "fast": (3.0, 6.0)}


def _scene(lanes, states):
    """Arc lengths, (2, 6) exact states and (2, 4) perceived (x, y, vx, vy) of two CAVs."""
    s, state = [], np.zeros((2, 6))
    for k, (ln, name) in enumerate(zip(lanes, states, strict=True)):
        s_e = next(c[1] for c in lane_conflicts(ROAD, ln) if c[0] == lanes[1 - k])
        before, v = STATES[name]
        s.append(s_e - CLR - before)
        lane = ROAD.lanes[ln]
        state[k, :4] = (*lane.position(s[k]), float(lane.heading(s[k])), v)
    others = np.c_[state[:, :2], state[:, 3:4] * np.c_[np.cos(state[:, 2]), np.sin(state[:, 2])]]
    return s, state, others


def _commits(lanes, s, state, cfg=BC):
    return {k: committed_lanes(ROAD, lanes[k], s[k], state[k, 3], cfg, VC) for k in range(2)}


def _reports(lanes) -> np.ndarray:
    """(2, n_lanes) lane reports as the environment makes them: each CAV (centred) on its lane.

    Without them a CAV on a shared approach is taken on every movement of it, and the ego
    yields if it yields on any: the pair's order is exact only where each knows the other's
    lane (``BarrierConfig.lane_reports`` "cav" or "all", the default)."""
    out = np.zeros((2, len(ROAD.lanes)))
    out[[0, 1], list(lanes)] = CENTRED
    return out


def _constrains(k, lanes, states, rank, cfg=BC) -> bool:
    """True when CAV ``k`` keeps the crossing constraint of the other CAV."""
    s, state, others = _scene(lanes, states)
    sel = select(
        state[k], k, lanes[k], s[k], 0.0, False, others, np.array([CAV, CAV]), ROAD, cfg, VC,
        _commits(lanes, s, state, cfg), _reports(lanes), rank,
    )  # fmt: skip
    return any(nb.index == 1 - k and nb.case == CROSSING for nb in sel.neighbours)


def test_the_states_span_the_commit_bits_and_the_hurry():
    for lanes in PAIRS:
        for states in itertools.product(STATES, repeat=2):
            s, state, _ = _scene(lanes, states)
            com = _commits(lanes, s, state)
            for k in range(2):
                assert (lanes[1 - k] in com[k]) == (states[k] in ("crawl", "fast"))
        # a fast committed CAV could clear the zone ahead of a far one, a crawler cannot
        for mine, theirs, ok in (("fast", "far", True), ("crawl", "free", False)):
            s, state, _ = _scene(lanes, (mine, theirs))
            s_e, s_o = next(c[1:3] for c in lane_conflicts(ROAD, lanes[0]) if c[0] == lanes[1])
            assert ok == cross_ahead_ok(
                ROAD, lanes[0], s[0], state[0, 3], s_e, s_o, s[1], state[1, 3], BC, CLR
            )


def _ranks():
    yield None
    for levels in (2, 3):
        for q in itertools.product(range(levels), repeat=2):
            yield ranks(2, np.arange(2), np.array(q))


@pytest.mark.parametrize("lanes", PAIRS, ids=["S0s-W0s", "N0s-S0l"])
def test_exactly_one_of_a_cav_pair_yields_for_every_commit_and_priority(lanes):
    for states in itertools.product(STATES, repeat=2):
        committed = [st in ("crawl", "fast") for st in states]
        for rank in _ranks():
            c0 = _constrains(0, lanes, states, rank)
            c1 = _constrains(1, lanes, states, rank)
            what = (states, None if rank is None else rank.tolist())
            assert c0 != c1, what  # never both yield, never both first
            if committed[0] != committed[1]:
                assert c0 == committed[1], what  # the committed one goes first
            else:
                assert c1 == goes_first(0, 1, rank), what  # the priority order decides


def test_the_order_is_antisymmetric_and_the_commit_bit_ranks_first():
    for rank in _ranks():
        for ci, cj in itertools.product((False, True), repeat=2):
            assert crosses_first(0, 1, rank, ci, cj) != crosses_first(1, 0, rank, cj, ci)
            if ci != cj:
                assert crosses_first(0, 1, rank, ci, cj) == ci
            else:
                assert crosses_first(0, 1, rank, ci, cj) == goes_first(0, 1, rank)


def test_a_commit_bit_that_decides_asks_no_level_question():
    rank = ranks(2, np.arange(2), np.array([0, 1]))
    with recording() as log:
        assert not crosses_first(0, 1, rank, False, True)
    assert log == set()
    with recording() as log:
        assert crosses_first(0, 1, rank, True, True)
    assert log == {(0, 1, 0, 1)}


def test_negative_control_the_old_rule_lets_a_committed_second_cav_wait(monkeypatch):
    """The rule before the fix in place of ``crosses_first`` (the ego goes first iff the
    priority says so and the other is not committed): the pairwise check fails wherever the
    higher-index CAV is committed, both keep the other's constraint. (On main the committed
    CAV also dropped a CAV it could clear the zone ahead of, so there ``far``-``fast`` and
    ``far``-``crawl`` went through; every other committed CAV 1 waited.)"""

    def old(i, j, rank, committed_i, committed_j):
        return goes_first(i, j, rank) and not committed_j

    monkeypatch.setattr(crossings, "crosses_first", old)
    for lanes in PAIRS:
        both = {
            states
            for states in itertools.product(STATES, repeat=2)
            if _constrains(0, lanes, states, None) and _constrains(1, lanes, states, None)
        }
        assert both == {(a, b) for a in STATES for b in ("crawl", "fast")}, lanes


@pytest.mark.slow
@pytest.mark.parametrize("rule", ["commit_first", "old"])
def test_the_pair_goes_through_in_the_closed_loop(rule, monkeypatch):
    """The episode with commitment moved earlier (``commit_margin`` 3 m instead of 1 m, which
    makes the one-sided commitment of the module doc happen): CAVs 0 and 1 go through in turn.
    Negative control: with the old rule they wait for each other to the end (no CAV reaches
    its destination; main at 2aeaeb2 drives this same episode, efficiency 2.643)."""
    from safe_rmm.eval.envspec import EnvSpec
    from safe_rmm.eval.episode import run_episode
    from safe_rmm.eval.policies import PolicySpec
    from safe_rmm.settings import load_config

    if rule == "old":
        monkeypatch.setattr(
            crossings, "crosses_first", lambda i, j, rank, ci, cj: goes_first(i, j, rank) and not cj
        )
    cfg = load_config("intersection", sets=["barrier.commit_margin=3.0"])
    env = EnvSpec(cfg, "adv_ctrl", "robust_mpc")()
    rec = run_episode(env, PolicySpec("scripted", "keep_lane_max")(env), 889305683)
    assert not rec.collided, rec.collisions
    if rule == "old":
        assert rec.success == 0.0
    else:
        assert rec.success >= 2 / 3  # CAVs 0 and 1 at least
