"""Per-agent rewards (SPEC 3, paper Eq. 1): reported terms, collision and MPC penalties, and the
own/team mixing of ``safe_rmm.env.reward``."""

from __future__ import annotations

import math

import numpy as np
import pytest

import safe_rmm
from safe_rmm.control.base import Controller
from safe_rmm.control.simple import LaneKeepingController
from safe_rmm.env.reward import (
    TERMS,
    RewardConfig,
    mix,
    numpy_sum,
    own_terms,
    step_terms,
    term_dict,
    weights,
)

SCENARIOS = ("intersection", "highway")


def _rollout(scenario, seed, policy="random", noise="rand", controller=None, **overrides):
    """Whole episode; returns the env and per-step (rewards, terminations, infos) triples."""
    env = safe_rmm.make_env(scenario, noise=noise, seed=seed, controller=controller, **overrides)
    obs, _ = env.reset()
    rng = np.random.default_rng(seed)
    steps = []
    while env.agents:
        if policy == "random":
            acts = {a: int(rng.choice(np.flatnonzero(obs[a]["action_mask"]))) for a in env.agents}
        else:
            acts = {a: policy for a in env.agents}
        obs, rew, term, trunc, infos = env.step(acts)
        steps.append((rew, term, infos, env.world.state.copy()))
    return env, steps


# ---------------------------------------------------------------------------- pure functions
def test_mix_is_the_mu_weighted_sum():
    rng = np.random.default_rng(0)
    for w in (0.0, 0.3, 0.8, 1.0):
        cfg = RewardConfig(own_weight=w)
        own = {t: rng.normal(size=5) for t in TERMS}
        n = 5
        mu = np.full((n, n), (1 - w) / n) + w * np.eye(n)  # mu_ii = w + (1-w)/N, mu_ij = (1-w)/N
        mixed = mix(cfg, own)
        assert set(mixed) == set(TERMS)
        for t in TERMS:
            np.testing.assert_allclose(mixed[t], mu @ own[t], rtol=1e-12, atol=1e-12)
        # the team total is preserved by the mixing (rows and columns of mu sum to 1)
        total = sum(own[t].sum() for t in TERMS)
        assert sum(mixed[t].sum() for t in TERMS) == pytest.approx(total, abs=1e-10)


def test_own_terms_follow_the_weights():
    cfg = RewardConfig(
        w_velocity=0.2,
        w_destination=2.0,
        arrival_bonus=1.5,
        collision_penalty=7.0,
        mpc_penalty=0.25,
    )
    speed = np.array([0.5, 1.0, 0.0])
    gain = np.array([0.1, 0.0, 0.05])
    arrived = np.array([False, True, False])
    hits = np.array([0.0, 0.0, 2.0])
    fallback = np.array([0.0, 0.5, 1.0])
    own = own_terms(cfg, speed, gain, arrived, hits, fallback)
    np.testing.assert_allclose(own["velocity"], 0.2 * speed)
    np.testing.assert_allclose(own["destination"], 2.0 * gain + 1.5 * arrived)
    np.testing.assert_allclose(own["collision"], -7.0 * hits)
    np.testing.assert_allclose(own["mpc"], -0.25 * fallback)


def _bits(a):
    return np.ascontiguousarray(a, dtype=np.float64).tobytes()


def test_numpy_sum_is_numpys_sum_bit_for_bit():
    rng = np.random.default_rng(0)
    for n in range(1, 129):
        for _ in range(40):
            v = rng.standard_normal(n) * 10.0 ** rng.integers(-8, 8, n)
            v[rng.random(n) < 0.3] = -0.0  # signed zeros must come out as numpy's
            assert _bits(numpy_sum(v)) == _bits(v.sum()), n
        assert _bits(numpy_sum(np.full(n, -0.0))) == _bits(np.full(n, -0.0).sum())


def test_term_dict_names_the_terms_in_order():
    assert list(term_dict([1.0, 2.0, 3.0, 4.0]).items()) == list(
        zip(TERMS, [1.0, 2.0, 3.0, 4.0], strict=True)
    )


def test_step_terms_kernel_equals_own_terms_then_mix():
    """The env's one-call kernel gives the numbers of the dict functions, bit for bit."""
    rng = np.random.default_rng(1)
    for trial in range(300):
        m = int(rng.integers(1, 9))
        cfg = RewardConfig(
            w_velocity=rng.uniform(0, 1),
            w_destination=rng.uniform(0, 5),
            arrival_bonus=rng.uniform(0, 2),
            collision_penalty=rng.uniform(0, 20),
            mpc_penalty=rng.uniform(0, 1),
            own_weight=float(rng.choice([0.0, 0.8, 1.0, rng.uniform()])),
        )
        n, ticks = m + 3, int(rng.integers(1, 6))
        cav_idx = rng.permutation(n)[:m]
        lane = rng.integers(0, 4, n)
        limit = rng.uniform(5, 25, 4)
        last = rng.uniform(0, 1, m)
        progress = np.where(
            rng.random(m) < 0.3, 1.0, np.minimum(last + rng.uniform(-0.1, 0.2, m), 1.0)
        )
        done = rng.random(m) < 0.3
        speed_sum = rng.uniform(0, 20 * ticks, m)
        hits = rng.integers(0, 3, m).astype(float) * (rng.random(m) < 0.3)
        fallback = rng.integers(0, ticks + 1, m) / ticks * (trial % 2)
        arrived = np.zeros(m, dtype=bool)
        got = step_terms(
            progress,
            last,
            done,
            arrived,
            speed_sum,
            ticks,
            limit,
            lane,
            cav_idx,
            hits,
            fallback,
            weights(cfg),
        )
        # the reference: the per-step inputs as the env defined them, then the dict functions
        live = ~done
        speed = np.where(live, speed_sum / ticks / limit[lane[cav_idx]], 0.0)
        gain = np.where(live, np.maximum(progress - last, 0.0), 0.0)
        new = np.where(live & (progress >= 1.0), 1.0, 0.0)
        want = mix(
            cfg,
            own_terms(
                cfg, speed, gain, new, np.where(live, hits, 0.0), np.where(live, fallback, 0.0)
            ),
        )
        for t, name in enumerate(TERMS):
            assert _bits(got[:, t]) == _bits(want[name]), (trial, name)
        np.testing.assert_array_equal(arrived, new == 1.0)


# ------------------------------------------------------------------------------ in the env
@pytest.mark.parametrize("scenario", SCENARIOS)
def test_terms_sum_to_the_reward_every_step(scenario):
    for seed in (0, 1):
        _, steps = _rollout(scenario, seed)
        assert steps
        for rew, _, infos, _ in steps:
            for a, r in rew.items():
                terms = infos[a]["reward_terms"]
                assert set(terms) == set(TERMS)
                assert math.isfinite(r)
                assert sum(terms.values()) == pytest.approx(r, rel=1e-12, abs=1e-12)
                assert terms["velocity"] >= 0 and terms["destination"] >= 0
                assert terms["collision"] <= 0 and terms["mpc"] <= 0


def _first_crashes(steps):
    seen, out = set(), []
    for n, (rew, _, infos, _) in enumerate(steps):
        for a in rew:
            if infos[a]["crashed"] and a not in seen:
                seen.add(a)
                out.append((n, a))
    return out


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_collision_gives_a_negative_collision_term(scenario):
    """KEEP_LANE_MAX ignores everyone: crashes happen (SPEC 2); each one is penalised, own and
    team, at the step it happens, and ends the agent."""
    pen = RewardConfig().collision_penalty
    crashes = []
    for seed in range(4):
        _, steps = _rollout(scenario, seed, policy=0, noise="none", reward={"own_weight": 1.0})
        for n, a in _first_crashes(steps):
            rew, term, infos, _ = steps[n]
            c = infos[a]["reward_terms"]["collision"]
            assert c < 0, f"{scenario} seed {seed}: crash of {a} without a penalty"
            # own weight 1: a whole number of collision onsets, each -penalty
            assert c / -pen == pytest.approx(round(c / -pen)) and round(c / -pen) >= 1
            assert term[a]
            crashes.append((seed, n, a))
    assert crashes, f"no collision at all in {scenario} with KEEP_LANE_MAX"


def test_collision_free_steps_have_zero_collision_term():
    for scenario in SCENARIOS:
        _, steps = _rollout(scenario, 0, policy=0, noise="none", reward={"own_weight": 1.0})
        for rew, _, infos, _ in steps:
            for a in rew:
                if not infos[a]["crashed"]:
                    assert infos[a]["reward_terms"]["collision"] == 0.0


@pytest.mark.parametrize("scenario", SCENARIOS)
@pytest.mark.parametrize("w", [0.0, 0.3, 0.8])
def test_team_mixing_in_env(scenario, w):
    """Same seed and actions: own_weight only changes the rewards. With own_weight = 1 we read
    the own terms; any other weight must give w * own_i + (1 - w) * mean_j own_j, where a
    finished CAV j achieves nothing (own_j = 0) but still counts in N."""
    _, own_steps = _rollout(scenario, 3, reward={"own_weight": 1.0})
    _, mix_steps = _rollout(scenario, 3, reward={"own_weight": w})
    assert len(own_steps) == len(mix_steps)
    agents = safe_rmm.make_env(scenario).possible_agents
    for (r1, _, i1, s1), (rw, _, iw, sw) in zip(own_steps, mix_steps, strict=True):
        np.testing.assert_array_equal(s1, sw)
        assert set(r1) == set(rw)
        for t in TERMS:
            own = np.array([i1[a]["reward_terms"][t] if a in i1 else 0.0 for a in agents])
            for k, a in enumerate(agents):
                if a in rw:
                    want = w * own[k] + (1 - w) * own.mean()
                    assert iw[a]["reward_terms"][t] == pytest.approx(want, abs=1e-12)


def test_team_shares_a_collision():
    """With own_weight < 1, the CAVs that did not crash also feel a crash (the team term)."""
    found = False
    for seed in range(4):
        _, steps = _rollout(
            "intersection", seed, policy=0, noise="none", reward={"own_weight": 0.5}
        )
        for n, _ in _first_crashes(steps):
            rew, _, infos, _ = steps[n]
            shares = {infos[b]["reward_terms"]["collision"] for b in rew if not infos[b]["crashed"]}
            if shares:
                assert len(shares) == 1, "bystanders feel the same team share"
                assert shares.pop() < 0
                found = True
    assert found, "no crash with a surviving bystander in 4 seeds"


def test_destination_adds_up_to_the_route_and_bonus():
    """Own weight 1: the destination terms of an arriving CAV sum to w_destination times the
    route share it covered, plus the one-off arrival bonus."""
    cfg = RewardConfig()
    arrivals = 0
    for seed in range(3):
        env = safe_rmm.make_env("intersection", seed=seed, reward={"own_weight": 1.0})
        env.reset()
        p0 = dict(zip(env.possible_agents, env.progress.copy(), strict=True))
        total = dict.fromkeys(env.possible_agents, 0.0)
        last = {}
        while env.agents:
            _, rew, _, _, infos = env.step({a: 0 for a in env.agents})
            for a in rew:
                total[a] += infos[a]["reward_terms"]["destination"]
                last[a] = infos[a]
        for a, info in last.items():
            want = cfg.w_destination * (info["progress"] - p0[a])
            if info["arrived"]:
                assert info["progress"] == pytest.approx(1.0)
                want += cfg.arrival_bonus
                arrivals += 1
            assert total[a] == pytest.approx(want, abs=1e-9)
    assert arrivals > 0


class _AlwaysFallback(Controller):
    """Lane keeping whose every command is flagged as the safe fallback."""

    name = "always_fallback"

    def __init__(self):
        self.inner = LaneKeepingController()

    def control(self, scene):
        results = self.inner.control(scene)
        for r in results:
            r.fallback = True
        return results


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_mpc_fallback_penalty(scenario):
    pen = RewardConfig().mpc_penalty
    _, steps = _rollout(
        scenario,
        1,
        policy=3,
        noise="none",
        controller=_AlwaysFallback(),
        reward={"own_weight": 1.0},
    )
    assert steps
    for rew, _, infos, _ in steps:
        for a in rew:
            assert infos[a]["reward_terms"]["mpc"] == pytest.approx(-pen)
            assert sum(infos[a]["reward_terms"].values()) == pytest.approx(rew[a], abs=1e-12)
    _, steps = _rollout(scenario, 1, policy=3, noise="none", reward={"own_weight": 1.0})
    for rew, _, infos, _ in steps:
        for a in rew:
            assert infos[a]["reward_terms"]["mpc"] == 0.0


def test_velocity_term_tracks_speed():
    """Own weight 1: the velocity term is w_velocity * (mean speed over the step) / limit."""
    cfg = RewardConfig()
    env = safe_rmm.make_env("highway", seed=2, reward={"own_weight": 1.0})
    env.reset()
    limit = env.cfg.scenario.speed_limit
    ticks = env.cfg.env.ticks_per_decision
    # a twin with decision_period = control_period samples the speed at every tick
    twin = safe_rmm.make_env(
        "highway", seed=2, reward={"own_weight": 1.0}, decision_period=env.cfg.env.control_period
    )
    twin.reset()
    for _ in range(5):
        _, rew, _, _, infos = env.step({a: 5 for a in env.agents})  # KL_2: speed changes
        speeds = []
        for _ in range(ticks):
            twin.step({a: 5 for a in twin.agents})
            speeds.append(twin.world.state[twin.world.cav_idx, 3].copy())
        np.testing.assert_array_equal(twin.world.state, env.world.state)
        mean = np.mean(speeds, axis=0)
        assert np.ptp(np.array(speeds), axis=0).min() > 1e-3, "speed constant: test is void"
        for k, a in enumerate(env.possible_agents):
            if a in rew:
                assert infos[a]["reward_terms"]["velocity"] == pytest.approx(
                    cfg.w_velocity * mean[k] / limit, rel=1e-9
                )
