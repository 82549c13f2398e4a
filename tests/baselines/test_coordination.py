"""The crossing-order policies: ``first_come`` (from the observation) and ``order_oracle``
(future-knowing search over CAV orders)."""

from __future__ import annotations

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
    assert oracle.last_search["rollouts"] == 3  # both orders of two CAVs, and first_come
    index_value, rule_value = oracle.value((0, 1), seed), oracle.value("first_come", seed)
    order = oracle.last_search["order"]
    best = oracle.value(order if isinstance(order, str) else tuple(order), seed)
    assert best >= max(index_value, rule_value)
    assert rec.efficiency_return == pytest.approx(best, abs=1e-12)
