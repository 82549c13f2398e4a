"""The crossing-order policies: ``first_come`` (from the observation) and ``order_oracle``
(future-knowing search over CAV orders)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import safe_rmm
from safe_rmm.baselines.coordination import FirstCome, OrderOracle, ranks_of
from safe_rmm.control.registry import make_controller
from safe_rmm.env.observation import N_EGO, PER_CONFLICT, PER_OTHER, n_lane_end
from safe_rmm.eval.episode import run_episode
from safe_rmm.settings import load_config

COORD = ["planner.action_set=coordinated"]


def _obs(cfg, ego_v, ego_dist, others):
    """An observation with the ego at speed ego_v (along +x) and observed vehicles
    ``(is_hdv, conflict, other_dist, speed)``."""
    o = cfg.observation
    x = np.zeros(n_lane_end(o) + PER_CONFLICT * o.n_neighbours, dtype=np.float32)
    x[3] = ego_v / o.vel_scale
    for r, (hdv, conf, dist, v) in enumerate(others):
        s, c = N_EGO + PER_OTHER * r, n_lane_end(o) + PER_CONFLICT * r
        x[s], x[s + 3], x[s + 4], x[s + 5] = 1.0, -ego_v / o.vel_scale, v / o.vel_scale, hdv
        x[c : c + 4] = conf, ego_dist / o.pos_scale, dist / o.pos_scale, 1.0
    return x


def test_first_come_yields_to_an_earlier_cav_only():
    cfg = load_config("intersection", sets=COORD)
    env = safe_rmm.make_env("intersection", config=cfg)
    fc, yield_action = FirstCome(env), cfg.planner.n_base * (cfg.planner.intent_levels - 1)
    assert fc.choose(_obs(cfg, 6.0, 30.0, [(0, 1, 10.0, 6.0)])) == yield_action  # earlier CAV
    assert fc.choose(_obs(cfg, 6.0, 10.0, [(0, 1, 30.0, 6.0)])) == 0  # the ego is first
    assert fc.choose(_obs(cfg, 6.0, 30.0, [(1, 1, 10.0, 6.0)])) == 0  # HDVs are not ordered
    assert fc.choose(_obs(cfg, 6.0, 30.0, [(0, 0, 10.0, 6.0)])) == 0  # no shared conflict


def test_policies_need_the_coordinated_set():
    env = safe_rmm.make_env("intersection")
    with pytest.raises(ValueError, match="coordinated"):
        FirstCome(env)
    with pytest.raises(ValueError, match="coordinated"):
        OrderOracle(env)


def test_ranks_realise_the_order():
    assert ranks_of((2, 0, 1)) == [1, 2, 0]


def test_oracle_is_never_below_the_index_order_and_replays_its_value():
    cfg = load_config(
        "intersection",
        sets=[*COORD, "planner.intent_levels=2", "scenario.n_cavs=2", "scenario.episode_time=5"],
    )
    env = safe_rmm.make_env(
        "intersection", config=cfg, controller=make_controller("robust_mpc", cfg)
    )
    oracle = OrderOracle(env)
    seed = 12
    rec = run_episode(env, oracle, seed)  # searches at reset, then plays the best order
    # both orders of two CAVs covered (one may replay the other), and first_come
    assert oracle.last_search["rollouts"] <= 3 and oracle.last_search["covered"] == 2
    assert oracle.last_search["exact"]
    index_value, rule_value = oracle.value((0, 1), seed), oracle.value("first_come", seed)
    order = oracle.last_search["order"]
    best = oracle.value(order if isinstance(order, str) else tuple(order), seed)
    assert best >= max(index_value, rule_value)
    assert rec.efficiency_return == pytest.approx(best, abs=1e-12)


def test_an_order_skipped_as_a_replay_drives_the_same_episode():
    """Every order of three CAVs simulated: whenever the search would skip order B as a replay
    of A's rollout, B's own rollout has A's value bit for bit; and the orders are not all one
    class (the log is not vacuous: some pair of orders differs in value and neither replays
    the other)."""
    n = 3
    cfg = load_config(
        "intersection",
        sets=[*COORD, f"planner.intent_levels={n}", "scenario.episode_time=8"],
    )
    env = safe_rmm.make_env(
        "intersection", config=cfg, controller=make_controller("robust_mpc", cfg)
    )
    oracle, seed = OrderOracle(env), 3
    runs = {p: oracle.simulate(p, seed) for p in itertools.permutations(range(n))}
    world = oracle.twin.world.cav_idx
    replays, distinct = 0, 0
    for a, ra in runs.items():
        for b, rb in runs.items():
            wr = np.zeros(int(world.max()) + 1, dtype=np.int64)
            wr[world] = ranks_of(b)
            if ra.replayed_by(wr, n):
                replays += a != b
                assert rb.value == ra.value, (a, b)
            else:
                distinct += rb.value != ra.value
    assert replays > 0 and distinct > 0
    oracle.reset(seed)  # the search: exact, fewer rollouts than orders
    assert oracle.last_search["exact"] and oracle.last_search["covered"] == 6
    assert oracle.last_search["rollouts"] < 6 + 1
    assert oracle.value(tuple(range(n)), seed) <= max(r.value for r in runs.values())
    best = max(r.value for r in runs.values())
    order = oracle.last_search["order"]
    played = oracle.value(order if isinstance(order, str) else tuple(order), seed)
    assert played >= best


def test_the_search_is_exact_on_a_synthetic_episode():
    """search() with a synthetic simulator whose value depends only on which of CAVs 0 and 1
    goes first: it covers all 4! orders with two rollouts and finds the better class."""
    from safe_rmm.baselines.order_search import Rollout, search

    calls = []

    def simulate(order):
        calls.append(order)
        first = order.index(0) < order.index(1)
        log = {(0, 1, ranks_of(order)[0], ranks_of(order)[1])}
        return Rollout.of(order, 1.0 if not first else 0.5, log, set(), np.arange(4), 4)

    res = search(4, simulate, np.arange(4), 4, budget=100)
    assert res.exact and res.covered == 24 and res.rollouts == 2 == len(calls)
    assert res.value == 1.0 and res.order.index(1) < res.order.index(0)
    short = search(4, simulate, np.arange(4), 4, budget=1)
    assert not short.exact and short.rollouts == 1


def test_a_refused_level_is_the_yield_level_under_any_order():
    """A question logged while CAV 0 was refused (level L-1, planned 0) is answered under B
    with CAV 0 still at L-1; a refusal of A's last CAV binds B to plan it last too."""
    from safe_rmm.baselines.order_search import Rollout

    levels = 3
    r = Rollout.of((0, 1, 2), 0.0, {(0, 1, 2, 1)}, {0}, np.arange(3), levels)
    assert r.questions.tolist() == [[0, 1, 0, 1, 0]] and r.last == -1
    assert r.replayed_by(np.array(ranks_of((1, 0, 2))), levels)  # 1 before 0: same answer
    assert r.replayed_by(np.array(ranks_of((1, 2, 0))), levels)  # 0 planned last: yields
    # CAV 1 planned at the yield level too: the tie goes to the lower index, 0 first
    assert not r.replayed_by(np.array(ranks_of((0, 2, 1))), levels)
    last = Rollout.of((0, 1, 2), 0.0, {(2, 0, 2, 0)}, {2}, np.arange(3), levels)
    assert last.last == 2
    assert last.replayed_by(np.array(ranks_of((1, 0, 2))), levels)
    assert not last.replayed_by(np.array(ranks_of((2, 0, 1))), levels)
