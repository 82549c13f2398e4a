"""The policy adversary ``adv_policy`` (:mod:`safe_rmm.env.policy_attack`, its noise model and its
place in the environment): the error it picks lies in the box, leaves the ego exact, beats the
clean state and random box points for a probe of known sensitivity, finds the worst sign, does
nothing against a probe that ignores its observation, equals ``none`` at bound 0, is seeded, and
is refused without a probe."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

import safe_rmm
from safe_rmm.env.noise import AdvPolicy, NoiseConfig, make_noise
from safe_rmm.env.observation import N_EGO
from safe_rmm.env.policy_attack import NoProbeError, Search, kl, worst_error
from safe_rmm.robustness import PERCEPTION_BOUND

B = 5.5
N_CAV, N = 3, 6
OBSERVERS = np.array([4, 0, 2])  # not 0..n_cav-1, so that an own-row mix-up shows
A = 3


def _free(observers=OBSERVERS, n=N) -> np.ndarray:
    free = np.ones((len(observers), n))
    free[np.arange(len(observers)), observers] = 0.0
    return free


def _softmax(z: np.ndarray) -> np.ndarray:
    z = z - z.max(axis=1, keepdims=True)
    p = np.exp(z)
    return p / p.sum(axis=1, keepdims=True)


def _one_feature(j: int, c: int, w: float = 0.4):
    """Probabilities (n_cav, A) whose logits depend on the error on vehicle ``j``, component
    ``c`` only, asymmetrically: action 1's logit is w * e + 1, so that a negative error pushes
    the distribution towards the others less than a positive one pulls it towards action 1
    (the worst sign is +)."""

    def probs_of(error: np.ndarray) -> np.ndarray:
        z = np.zeros((len(error), A))
        z[:, 1] = 1.0 + w * error[:, j, c] + 0.05 * error[:, j, c] ** 2
        return _softmax(z)

    return probs_of


def _blind(error: np.ndarray) -> np.ndarray:
    return np.full((len(error), A), 1.0 / A)


def _attack(probs_of, search=None, seed=0):
    return worst_error(probs_of, _free(), search or Search(B), np.random.default_rng(seed))


def _random_box_kl(probs_of, points=200, seed=1) -> np.ndarray:
    """(points, n_cav) KL of random box points from the clean distribution."""
    rng, clean = np.random.default_rng(seed), probs_of(np.zeros((N_CAV, N, 4)))
    free = _free()[..., None]
    return np.stack(
        [kl(clean, probs_of(rng.uniform(-B, B, (N_CAV, N, 4)) * free)) for _ in range(points)]
    )


# ------------------------------------------------------------------------------------ the search
def test_the_worst_sign_of_a_sensitive_feature_is_found_and_nothing_else_moves():
    probs_of = _one_feature(j=1, c=2)
    att = _attack(probs_of)
    assert np.all(np.abs(att.error) <= B) and np.all(att.error[np.arange(N_CAV), OBSERVERS] == 0)
    grid = np.linspace(-B, B, 221)
    for k, i in enumerate(OBSERVERS):
        if i == 1:  # vehicle 1 is CAV 1's own row: nothing to perturb, nothing found
            assert att.kl[k] == 0.0 and np.all(att.error[k] == 0.0)
            continue
        assert att.error[k, 1, 2] == B  # the worst sign (the brute-force maximum below)
        e = np.zeros((N_CAV, N, 4))
        best = 0.0
        for v in grid:
            e[k, 1, 2] = v
            best = max(best, kl(probs_of(np.zeros_like(e)), probs_of(e))[k])
        assert att.kl[k] == pytest.approx(best)
        rest = att.error[k].copy()
        rest[1, 2] = 0.0
        assert np.all(rest == 0.0)  # the insensitive coordinates stay at the clean state
    rand = _random_box_kl(probs_of)
    assert np.all(att.kl >= rand.max(axis=0)) and np.all(att.kl >= 0.0)


def test_a_search_that_does_not_search_fails_the_random_point_check():
    """Negative control of the check above: with no vertices and no sweeps the search keeps the
    clean state, which random box points beat."""
    probs_of = _one_feature(j=1, c=2)
    att = _attack(probs_of, Search(B, vertices=0, sweeps=0))
    assert np.all(att.error == 0.0) and att.evaluations == 1
    assert np.any(att.kl < _random_box_kl(probs_of).max(axis=0))


def test_a_probe_that_ignores_the_observation_gets_the_clean_state():
    att = _attack(_blind)
    assert np.all(att.kl == 0.0) and np.all(att.error == 0.0)


def test_the_kl_is_that_of_the_returned_error_and_the_cost_is_bounded():
    probs_of = _one_feature(j=3, c=0)
    search = Search(B, vertices=5, sweeps=2)
    att = _attack(probs_of, search)
    clean = probs_of(np.zeros((N_CAV, N, 4)))
    assert np.allclose(att.kl, kl(clean, probs_of(att.error)))
    assert 1 < att.evaluations <= 1 + 5 + 2 * (17 + 3 * 4) * N


def test_the_search_is_seeded():
    probs_of = _one_feature(j=2, c=1)
    a, b = _attack(probs_of, seed=7), _attack(probs_of, seed=7)
    assert np.array_equal(a.error, b.error) and np.array_equal(a.kl, b.kl)


def test_bound_zero_is_the_clean_state():
    att = _attack(_one_feature(j=1, c=2), Search(0.0))
    assert np.all(att.error == 0.0) and att.evaluations == 1


def test_kl_of_identical_and_of_masked_out_distributions():
    p = np.array([[0.5, 0.5, 0.0]])
    assert kl(p, p)[0] == 0.0
    q = np.array([[1.0, 0.0, 0.0]])  # action 1 masked out after the perturbation
    assert kl(p, q)[0] == pytest.approx(0.5 * np.log(0.5) + 0.5 * np.log(0.5 / 1e-9), 1e-12)


# ------------------------------------------------------------------------------ the noise model
def test_the_model_refuses_to_start_without_a_probe():
    model = make_noise("adv_policy", NoiseConfig())
    assert isinstance(model, AdvPolicy)
    with pytest.raises(NoProbeError, match="probe"):
        model.reset(np.random.default_rng(0), OBSERVERS, N)
    env = safe_rmm.make_env("highway", noise="adv_policy", seed=0)
    with pytest.raises(NoProbeError, match="adv_policy"):
        env.reset(seed=0)


def test_its_bound_is_the_perception_bound_and_validated():
    cfg = NoiseConfig()
    assert cfg.adv_policy_bound == PERCEPTION_BOUND == cfg.bound("adv_policy")
    with pytest.raises(ValueError):
        NoiseConfig(adv_policy_bound=-1.0)


# ---------------------------------------------------------------------------- in the environment
def _sensitive(features: np.ndarray, masks: np.ndarray) -> np.ndarray:
    """Action 0's logit follows the nearest observed vehicle's dvx feature (world frame)."""
    z = np.zeros(masks.shape)
    z[:, 0] = 3.0 * features[:, N_EGO + 3]
    return _softmax(np.where(masks > 0, z, -1e9))


def _ignoring(features: np.ndarray, masks: np.ndarray) -> np.ndarray:
    return _softmax(np.where(masks > 0, 0.0, -1e9))


def _env(probe, sets=()):
    """A highway environment under ``adv_policy`` attacking ``probe`` (lane keeping)."""
    env = safe_rmm.make_env("highway", noise="adv_policy", seed=0, sets=sets)
    env.noise.set_probe(probe)
    return env


def _play(env, seed: int, steps: int = 6) -> list:
    """Observations, rewards and perceived states of the first ``steps`` decisions."""
    obs, _ = env.reset(seed=seed)
    out = [(obs, env.perceived.copy())]
    for _ in range(steps):
        if not env.agents:
            break
        obs, rew, *_ = env.step({a: 0 for a in obs})
        out.append((obs, rew, env.perceived.copy()))
    return out


def _same(a: list, b: list) -> bool:
    return pickle.dumps(a) == pickle.dumps(b)


def _env_decisions(env, seeds=(3, 4), steps=5):
    """Per decision of ``env`` (lane keeping, action 0): the held error's checks, and the KL
    (n_cav,) of the held error and of 30 random box points from the clean distribution."""
    seen: list = []
    perceive = env.perception.perceive

    def recorded(world):
        percept = perceive(world)
        seen.append(percept.error)
        return percept

    env.perception.perceive = recorded
    rows = []
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        for _ in range(steps):
            held, b = env.noise.held.copy(), env.cfg.noise.adv_policy_bound
            assert np.all(np.abs(held) <= b)
            cav = env.world.cav_idx
            assert np.all(held[np.arange(len(cav)), cav] == 0.0)  # the ego is exact
            # the observation handed out is that of the held error; the controller sees it too
            feats, masks = env._candidate_view(held)
            for k, a in enumerate(env.possible_agents):
                assert np.array_equal(obs[a]["observation"], feats[k])
            assert np.array_equal(env.perceived, env.truth[None] + held)
            clean = _sensitive(*env._candidate_view(np.zeros_like(held)))
            rng, free = np.random.default_rng(0), (1.0 - env.noise._ego[..., 0])[..., None]
            rand = [
                kl(clean, _sensitive(*env._candidate_view(rng.uniform(-b, b, held.shape) * free)))
                for _ in range(30)
            ]
            rows.append((kl(clean, _sensitive(feats, masks)), np.stack(rand)))
            seen.clear()
            obs, *_ = env.step({a: 0 for a in obs})
            ticks = seen[:-1]  # the last one is the next decision's, before its search
            assert ticks and all(np.array_equal(t, held) for t in ticks)  # held all period
    return rows


def _beats_random(rows) -> bool:
    """The search's KL is at least that of the mean random point for every (decision, CAV), and
    at least that of the best of 30 in 90 % of them (a local search: not always)."""
    got = np.concatenate([g for g, _ in rows])
    mean = np.concatenate([r.mean(axis=0) for _, r in rows])
    best = np.concatenate([r.max(axis=0) for _, r in rows])
    return bool(np.all(got >= mean) and np.mean(got >= best) >= 0.9 and got.max() > 0.0)


def test_in_the_env_the_error_lies_in_the_box_is_held_and_beats_random_points():
    assert _beats_random(_env_decisions(_env(_sensitive)))


def test_in_the_env_no_search_fails_the_random_point_check():
    """Negative control: the same check refuses the clean state (no vertices, no sweeps)."""
    sets = ["noise.adv_policy_vertices=0", "noise.adv_policy_sweeps=0"]
    assert not _beats_random(_env_decisions(_env(_sensitive, sets)))


def test_in_the_env_a_blind_probe_or_a_zero_bound_plays_the_none_episode():
    none = _play(safe_rmm.make_env("highway", noise="none", seed=0), seed=5)
    assert _same(_play(_env(_ignoring), seed=5), none)
    assert _same(_play(_env(_sensitive, ["noise.adv_policy_bound=0"]), seed=5), none)
    assert not _same(_play(_env(_sensitive), seed=5), none)  # control: the attack is visible


def test_in_the_env_the_attack_is_seeded():
    assert _same(_play(_env(_sensitive), seed=8), _play(_env(_sensitive), seed=8))


# ------------------------------------------------------ the controller's masks (robust MPC)
def _mpc_env(masks: str):
    """The intersection under the robust MPC (whose action masks depend on the perceived
    state), ``adv_policy`` scoring candidates with ``masks``; counts the controller's mask
    calls."""
    env = safe_rmm.make_env(
        "intersection",
        noise="adv_policy",
        controller="robust_mpc",
        seed=0,
        sets=[f"noise.adv_policy_masks={masks}"],
    )
    env.noise.set_probe(_sensitive)
    narrow, env.calls = env.controller.action_mask, []

    def counted(scene, k, m):
        env.calls.append(k)
        return narrow(scene, k, m)

    env.controller.action_mask = counted
    return env


def _mpc_decisions(env, steps: int = 4) -> list:
    """Per decision: (the controller's mask calls of its search, the search's KL (n_cav,),
    the exact KL of the held error: its own masks against the clean state's)."""
    obs, _ = env.reset(seed=2)
    rows = []
    for _ in range(steps):
        calls, got, held = len(env.calls), env.noise.last.kl, env.noise.held.copy()
        del env.calls[:]
        clean = _sensitive(*env._candidate_view(np.zeros_like(held)))
        exact = kl(clean, _sensitive(*env._candidate_view(held)))
        feats, masks = env._candidate_view(held)
        for a in env.agents:  # what the policy is handed: the held error's own observation
            i = env.possible_agents.index(a)
            assert np.array_equal(obs[a]["observation"], feats[i])
            assert np.array_equal(obs[a]["action_mask"], masks[i])
        rows.append((calls, got, exact))
        del env.calls[:]
        obs, *_ = env.step({a: 0 for a in obs})
        if not env.agents:
            break
    return rows


def test_clean_masks_compute_the_controllers_masks_twice_and_report_the_exact_kl():
    """Scored with the clean percept's masks, a decision asks the controller for masks twice
    per CAV (clean state, chosen error) and its KL is the chosen error's exact one; scored with
    each candidate's own (the negative control of the cost), once per evaluation."""
    clean, exact = _mpc_decisions(_mpc_env("clean")), _mpc_decisions(_mpc_env("exact"))
    n_cav = len(_mpc_env("clean").possible_agents)
    for calls, got, want in clean[1:]:  # the first row: reset's decision
        assert calls <= 2 * n_cav + n_cav  # + the observation's own masks after the step
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    assert any(np.any(w > 0) for _, _, w in clean)  # the attack does something
    for calls, got, want in exact[1:]:
        assert calls > 10 * n_cav
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)


def test_without_controller_masks_clean_and_exact_masks_play_the_same_episode():
    """Lane keeping restricts no mask: scoring with the clean masks is then exact."""
    exact = _play(_env(_sensitive, ["noise.adv_policy_masks=exact"]), seed=5)
    assert _same(_play(_env(_sensitive, ["noise.adv_policy_masks=clean"]), seed=5), exact)
