"""PettingZoo API of the CAV environment (SPEC 3): spaces, reset/step contract, masked actions."""

from __future__ import annotations

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

import safe_rmm
from safe_rmm.control.actions import CHANGE_LANE_LEFT, CHANGE_LANE_RIGHT, KEEP_LANE_MAX

SCENARIOS = ("intersection", "highway")
MODELS = ("none", "rand", "err_t", "err_v")


@pytest.mark.parametrize("noise", MODELS)
@pytest.mark.parametrize("scenario", SCENARIOS)
def test_parallel_api(scenario, noise):
    env = safe_rmm.make_env(scenario, noise=noise, seed=0)
    parallel_api_test(env, num_cycles=80)


def _random_actions(env, obs, rng):
    return {a: int(rng.choice(np.flatnonzero(obs[a]["action_mask"]))) for a in env.agents}


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_spaces_observations_and_state(scenario):
    env = safe_rmm.make_env(scenario, noise="rand", seed=1)
    obs, infos = env.reset()
    assert env.agents == env.possible_agents
    assert set(obs) == set(infos) == set(env.agents)
    rng = np.random.default_rng(0)
    n_actions = env.action_space(env.agents[0]).n
    steps = 0
    while env.agents:
        for a, o in obs.items():
            assert set(o) == {"observation", "action_mask"}
            assert o["observation"].dtype == np.float32
            assert o["action_mask"].dtype == np.int8
            assert o["action_mask"].shape == (n_actions,)
            assert set(np.unique(o["action_mask"])) <= {0, 1}
            # the lane-keeping actions are always available
            assert o["action_mask"][KEEP_LANE_MAX] == 1
            assert np.all(o["action_mask"][3:] == 1)
            assert env.observation_space(a).contains(o), f"{a} obs outside its space"
        state = env.state()
        assert state.shape == env.state_space.shape
        assert env.state_space.contains(state)
        obs, rew, term, trunc, infos = env.step(_random_actions(env, obs, rng))
        assert set(obs) == set(rew) == set(term) == set(trunc) == set(infos)
        assert all(isinstance(r, float) for r in rew.values())
        steps += 1
    # the episode ends by the episode time limit at the latest
    limit = env.cfg.scenario.episode_time / env.cfg.env.decision_period
    assert steps <= round(limit)
    assert env.world.time <= env.cfg.scenario.episode_time + 1e-9


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_step_advances_one_decision_period(scenario):
    env = safe_rmm.make_env(scenario, seed=2, decision_period=0.1)
    env.reset()
    t0 = env.world.time
    env.step({a: 3 for a in env.agents})
    assert env.world.time == pytest.approx(t0 + 0.1, abs=1e-9)


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_seed_in_constructor_equals_seed_in_reset(scenario):
    a = safe_rmm.make_env(scenario, noise="rand", seed=5)
    b = safe_rmm.make_env(scenario, noise="rand")
    oa, _ = a.reset()
    ob, _ = b.reset(seed=5, options={"anything": 1})
    for agent in oa:
        np.testing.assert_array_equal(oa[agent]["observation"], ob[agent]["observation"])
    np.testing.assert_array_equal(a.world.state, b.world.state)
    # and a re-seeded reset starts the same episode again
    a.step({x: 0 for x in a.agents})
    oc, _ = a.reset(seed=5)
    np.testing.assert_array_equal(a.world.state, b.world.state)
    for agent in oa:
        np.testing.assert_array_equal(oc[agent]["observation"], ob[agent]["observation"])


def test_successive_resets_give_new_episodes():
    env = safe_rmm.make_env("highway", seed=3)
    env.reset()
    first = env.world.state.copy()
    env.reset()
    assert not np.array_equal(first, env.world.state)


def _lane_of(env, k):
    return int(env.world.lane[env.world.cav_idx[k]])


def test_masked_lane_change_where_no_lane_exists_is_refused():
    """On a one-lane highway both lane changes are always masked; sending one anyway is refused
    with an error naming the agent, the action and the allowed ones (it used to be taken as
    KEEP_LANE_MAX silently), and the episode is not advanced."""
    env = safe_rmm.make_env("highway", seed=4, n_lanes=1, n_cavs=2, n_hdvs=2)
    obs, _ = env.reset()
    for a in env.agents:
        assert obs[a]["action_mask"][CHANGE_LANE_LEFT] == 0
        assert obs[a]["action_mask"][CHANGE_LANE_RIGHT] == 0
    state = env.world.state.copy()
    for act, name in (
        (CHANGE_LANE_LEFT, "CHANGE_LANE_LEFT"),
        (CHANGE_LANE_RIGHT, "CHANGE_LANE_RIGHT"),
    ):
        with pytest.raises(ValueError, match=rf"cav_0: action {act} \({name}\) is masked"):
            env.step({a: act for a in env.agents})
    np.testing.assert_array_equal(env.world.state, state)
    env.step({a: KEEP_LANE_MAX for a in env.agents})
    assert all(_lane_of(env, k) == 0 for k in range(len(env.possible_agents)))


def test_mask_follows_the_road_and_allowed_change_moves_lane():
    env = safe_rmm.make_env("highway", seed=6)
    obs, _ = env.reset()
    road = env.world.road
    checked = 0
    for k, agent in enumerate(env.possible_agents):
        lane = road.lanes[_lane_of(env, k)]
        mask = obs[agent]["action_mask"]
        if lane.left < 0:
            assert mask[CHANGE_LANE_LEFT] == 0
        if lane.right < 0:
            assert mask[CHANGE_LANE_RIGHT] == 0
        checked += 1
    assert checked == len(env.possible_agents)
    # an available change re-targets the lane; the masked one of another CAV does nothing
    k, agent = next(
        (k, a)
        for k, a in enumerate(env.possible_agents)
        if obs[a]["action_mask"][CHANGE_LANE_LEFT] == 1
    )
    before = _lane_of(env, k)
    target = road.lanes[before].left
    obs, *_ = env.step({**{a: KEEP_LANE_MAX for a in env.agents}, agent: CHANGE_LANE_LEFT})
    assert _lane_of(env, k) == target
    # while the change runs, further changes are masked
    if agent in obs:
        assert obs[agent]["action_mask"][CHANGE_LANE_LEFT] == 0
        assert obs[agent]["action_mask"][CHANGE_LANE_RIGHT] == 0


def test_actions_for_finished_agents_are_ignored():
    """Actions sent for agents that are already done change nothing, and they never return."""
    ref = safe_rmm.make_env("intersection", seed=7)
    env = safe_rmm.make_env("intersection", seed=7)
    ref.reset()
    env.reset()
    rng = np.random.default_rng(0)
    finished: set[str] = set()
    overlap = 0  # steps at which some agent is done and another still drives
    while ref.agents:
        acts = {a: 0 for a in ref.agents}
        junk = {a: int(rng.integers(3, env.n_actions)) for a in finished}
        overlap += bool(junk)
        _, rew, term, trunc, _ = ref.step(acts)
        env.step({**acts, **junk})
        np.testing.assert_array_equal(env.world.state, ref.world.state)
        assert not (set(rew) & finished), "a finished agent came back"
        finished |= {a for a in rew if term[a] or trunc[a]}
    assert finished == set(ref.possible_agents)
    assert overlap > 0, "no step with a finished agent: the test checks nothing"
