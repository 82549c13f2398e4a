"""Observations of SPEC 3 (``safe_rmm.env.observation`` and the env): layout, neighbours as
perceived, presence flags and padding, the exact ego, the layout of ``noise_scale``, and the
environment's one-call view equal to its parts."""

from __future__ import annotations

import numpy as np
import pytest

import safe_rmm
from safe_rmm.env.base_features import ego_features, observe
from safe_rmm.env.lane_features import lane_features
from safe_rmm.env.observation import (
    LANES,
    N_EGO,
    PER_LANE,
    PER_OTHER,
    ObservationConfig,
    n_base,
    n_features,
    noise_scale,
)
from safe_rmm.env.perception import lane_reports
from safe_rmm.sim.world import HDV

SCENARIOS = ("intersection", "highway")
MODELS = ("none", "rand", "err_t", "err_v")


def _truth(world):
    st = world.state
    return np.stack(
        [st[:, 0], st[:, 1], st[:, 3] * np.cos(st[:, 2]), st[:, 3] * np.sin(st[:, 2])], axis=1
    )


def _expected_others(env, k, perception_error):
    """Neighbour block of CAV k rebuilt from the true world state plus its reported error."""
    cfg = env.cfg.observation
    world = env.world
    truth = _truth(world)
    own = world.cav_idx[k]
    ids = [j for j in range(world.n) if j != own]
    perceived = truth[ids] + perception_error
    rel = perceived - truth[own]
    dist = np.hypot(rel[:, 0], rel[:, 1])
    keep = dist <= cfg.sense_range
    order = np.argsort(np.where(keep, dist, np.inf), kind="stable")[: int(keep.sum())]
    block = np.zeros((cfg.n_neighbours, PER_OTHER))
    for slot, r in enumerate(order[: cfg.n_neighbours]):
        block[slot] = [
            1.0,
            rel[r, 0] / cfg.pos_scale,
            rel[r, 1] / cfg.pos_scale,
            rel[r, 2] / cfg.vel_scale,
            rel[r, 3] / cfg.vel_scale,
            float(world.kind[ids[r]] == HDV),
        ]
    return block


@pytest.mark.parametrize("noise", MODELS)
@pytest.mark.parametrize("scenario", SCENARIOS)
def test_shapes_and_neighbours_as_perceived(scenario, noise):
    env = safe_rmm.make_env(scenario, noise=noise, seed=2)
    obs, infos = env.reset()
    k_nb = env.cfg.observation.n_neighbours
    assert n_base(env.cfg.observation) == N_EGO + PER_OTHER * k_nb
    assert n_features(env.cfg.observation) == n_base(env.cfg.observation) + LANES * PER_LANE
    rng = np.random.default_rng(0)
    for _ in range(25):
        for k, a in enumerate(env.possible_agents):
            if a not in obs:
                continue
            vec = obs[a]["observation"]
            assert vec.shape == (n_features(env.cfg.observation),) and vec.dtype == np.float32
            got = vec[N_EGO : N_EGO + PER_OTHER * k_nb].reshape(k_nb, PER_OTHER)
            want = _expected_others(env, k, infos[a]["perception_error"])
            np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-5)
        if not env.agents:
            break
        acts = {a: int(rng.choice(np.flatnonzero(obs[a]["action_mask"]))) for a in env.agents}
        obs, _, _, _, infos = env.step(acts)


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_padding_when_fewer_vehicles_than_k(scenario):
    env = safe_rmm.make_env(
        scenario, seed=1, observation={"n_neighbours": 8, "sense_range": 5000.0}
    )
    obs, _ = env.reset()
    n_other = env.n_vehicles - 1
    assert n_other < 8
    for _ in range(10):
        for o in obs.values():
            vec = o["observation"]
            assert vec.shape == (n_features(env.cfg.observation),)
            slots = vec[N_EGO : N_EGO + PER_OTHER * 8].reshape(8, PER_OTHER)
            np.testing.assert_array_equal(slots[:n_other, 0], 1.0)
            np.testing.assert_array_equal(slots[n_other:], 0.0)
            # nearest first
            d = np.hypot(slots[:n_other, 1], slots[:n_other, 2])
            assert np.all(np.diff(d) >= -1e-6)
            # is_hdv flags count the HDVs (every other vehicle is present)
            assert slots[:n_other, 5].sum() == env.cfg.scenario.n_hdvs
        if not env.agents:
            break
        obs, *_ = env.step({a: 3 for a in env.agents})


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_presence_flags_are_a_prefix(scenario):
    """Default sensing range, k = 8: present slots come first, then zero padding."""
    env = safe_rmm.make_env(scenario, seed=3, noise="rand", observation={"n_neighbours": 8})
    obs, _ = env.reset()
    n_other = env.n_vehicles - 1
    for _ in range(10):
        for o in obs.values():
            slots = o["observation"][N_EGO : N_EGO + PER_OTHER * 8].reshape(8, PER_OTHER)
            m = int(slots[:, 0].sum())
            assert m <= n_other
            np.testing.assert_array_equal(slots[:m, 0], 1.0)
            np.testing.assert_array_equal(slots[m:], 0.0)
        if not env.agents:
            break
        obs, *_ = env.step({a: 3 for a in env.agents})


def test_out_of_range_vehicles_are_absent():
    env = safe_rmm.make_env("highway", seed=1, observation={"sense_range": 1e-3})
    obs, _ = env.reset()
    for o in obs.values():
        np.testing.assert_array_equal(o["observation"][N_EGO : n_base(env.cfg.observation)], 0.0)


@pytest.mark.parametrize("scenario", SCENARIOS)
@pytest.mark.parametrize("noise", ["rand", "err_t", "err_v"])
def test_ego_features_and_truth_unaffected_by_noise(scenario, noise):
    """The lane-keeping controller ignores others, so the true trajectory, the ego features and
    the centralised state must not depend on the noise at all; the neighbour block must."""
    ref = safe_rmm.make_env(scenario, noise="none", seed=4)
    env = safe_rmm.make_env(scenario, noise=noise, seed=4)
    o_ref, _ = ref.reset()
    o_noi, _ = env.reset()
    rng = np.random.default_rng(1)
    neighbour_diff = False
    steps = 0
    while True:
        assert set(o_ref) == set(o_noi)
        for a in o_ref:
            np.testing.assert_array_equal(
                o_noi[a]["observation"][:N_EGO], o_ref[a]["observation"][:N_EGO]
            )
            np.testing.assert_array_equal(o_noi[a]["action_mask"], o_ref[a]["action_mask"])
            neighbour_diff |= not np.array_equal(
                o_noi[a]["observation"][N_EGO:], o_ref[a]["observation"][N_EGO:]
            )
        np.testing.assert_array_equal(env.world.state, ref.world.state)
        np.testing.assert_array_equal(env.state(), ref.state())
        if not ref.agents or steps == 50:
            break
        acts = {a: int(rng.choice(np.flatnonzero(o_ref[a]["action_mask"]))) for a in ref.agents}
        o_ref, *_ = ref.step(acts)
        o_noi, *_ = env.step(acts)
        steps += 1
    if noise != "err_t" or ref.world.time > env.cfg.noise.err_t_start[1]:
        assert neighbour_diff, f"{noise} never changed an observation"


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_ego_features_match_the_true_state(scenario):
    env = safe_rmm.make_env(scenario, noise="rand", seed=5)
    obs, _ = env.reset()
    vs = env.cfg.observation.vel_scale
    for _ in range(10):
        world = env.world
        for k, a in enumerate(env.possible_agents):
            if a not in obs:
                continue
            ego = obs[a]["observation"][:N_EGO]
            x, y, psi, v, acc = world.state[world.cav_idx[k], :5]
            want_idx = {
                3: v * np.cos(psi) / vs,
                4: v * np.sin(psi) / vs,
                5: acc / env.cfg.vehicle.a_max,
                6: np.cos(psi),
                7: np.sin(psi),
                11: world.time / env.cfg.scenario.episode_time,
            }
            for i, want in want_idx.items():
                assert ego[i] == pytest.approx(want, rel=1e-5, abs=1e-6), f"ego feature {i}"
            assert 0.0 <= ego[0] <= 1.0
        if not env.agents:
            break
        obs, *_ = env.step({a: 0 for a in env.agents})


# ------------------------------------------------------------------------------ noise_scale
def test_noise_scale_layout():
    cfg = ObservationConfig(n_neighbours=3, pos_scale=40.0, vel_scale=25.0)
    scale = noise_scale(cfg)
    assert scale.shape == (n_features(cfg),)
    np.testing.assert_array_equal(scale[:N_EGO], 0.0)
    for slot in range(3):
        s = scale[N_EGO + PER_OTHER * slot : N_EGO + PER_OTHER * (slot + 1)]
        np.testing.assert_allclose(s, [0, 1 / 40, 1 / 40, 1 / 25, 1 / 25, 0], rtol=1e-6)


# ------------------------------------------------------------------------------------ agent_view
@pytest.mark.parametrize("noise", MODELS)
@pytest.mark.parametrize("scenario", SCENARIOS)
def test_agent_view_equals_its_parts(scenario, noise):
    """The env's one-call kernel gives exactly what its parts give one by one: truth, perceived
    = truth + error, observe() and the lane block, the planner's masks and the errors on the
    others."""
    env = safe_rmm.make_env(scenario, noise=noise, seed=6)
    obs, infos = env.reset()
    rng = np.random.default_rng(6)
    while True:
        world = env.world
        idx = world.cav_idx
        truth = world.truth()
        perceived = truth[None] + env.error
        np.testing.assert_array_equal(env.truth, truth)
        np.testing.assert_array_equal(env.perceived, perceived)
        masks = env.planner.masks(world)
        cfg = env.cfg
        ego = ego_features(
            world.state,
            world.s,
            world.d,
            world.lane,
            idx,
            env.spawn.start_s,
            env.spawn.dest_s,
            env.planner.changing,
            env.lanes.speed_limit,
            env._stop_s,
            env.layout.signal is not None,
            world.lane_width,
            cfg.observation.pos_scale,
            cfg.observation.vel_scale,
            cfg.vehicle.a_max,
            world.time / cfg.scenario.episode_time,
        )
        np.testing.assert_array_equal(env.progress, ego[:, 0])
        feats = observe(
            cfg.observation, truth[idx], idx, perceived, (world.kind == HDV).astype(float), ego
        )
        own = world.lane[idx]
        lanes = np.stack([own, env.lanes.left[own], env.lanes.right[own]], 1).astype(np.int64)
        psi = world.state[idx, 2]
        block = lane_features(
            cfg.observation,
            truth[idx],
            idx,
            np.stack([np.cos(psi), np.sin(psi)], 1),
            perceived,
            lane_reports(world) > 0.0,
            lanes,
        )
        feats = np.concatenate([feats, block], axis=1)
        for k, a in enumerate(env.possible_agents):
            if a in obs:
                assert obs[a]["observation"].tobytes() == feats[k].tobytes()
                assert obs[a]["action_mask"].tobytes() == masks[k].tobytes()
                others = np.delete(env.error[k], idx[k], axis=0)
                assert infos[a]["perception_error"].tobytes() == others.tobytes()
        if not env.agents:
            break
        acts = {a: int(rng.choice(np.flatnonzero(obs[a]["action_mask"]))) for a in env.agents}
        obs, _, _, _, infos = env.step(acts)
