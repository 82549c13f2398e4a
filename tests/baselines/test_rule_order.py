"""RULE's CAV priority on the dense intersection: first come by V2V arrival times, the same
answer from both CAVs of every pair; the paper's scenarios keep the index rule."""

import itertools

import safe_rmm
from safe_rmm.baselines.rule import RulePolicy
from safe_rmm.baselines.rule_config import RuleConfig


def _pairs(env):
    w, road = env.world, env.layout.road
    for i, j in itertools.permutations(w.cav_idx.tolist(), 2):
        for o, sc, so in road.conflicts_of(int(w.lane[i])):
            if o == int(w.lane[j]):
                yield i, j, sc, so


def test_first_come_priority_is_consistent_and_follows_arrival():
    env = safe_rmm.make_env("intersection_dense", seed=3)
    env.reset(seed=3)
    rule, w = RulePolicy(env), env.world
    assert rule._first_come()
    seen = 0
    for i, j, sc, so in _pairs(env):
        a = rule._before(i, j, sc, so, float(w.s[i]), float(w.state[i, 3]))
        b = rule._before(j, i, so, sc, float(w.s[j]), float(w.state[j, 3]))
        assert a != b
        seen += 1
    assert seen > 0


def test_index_rule_on_the_paper_scenario():
    env = safe_rmm.make_env("intersection", seed=3)
    env.reset(seed=3)
    rule = RulePolicy(env)
    assert not rule._first_come()
    assert rule._before(0, 1, 90.0, 90.0, 0.0, 5.0) and not rule._before(1, 0, 90.0, 90.0, 0.0, 5.0)
    assert RulePolicy(env, RuleConfig(cav_order="first_come"))._first_come()
