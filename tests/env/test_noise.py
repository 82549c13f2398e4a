"""The state-uncertainty models of SPEC 4 (``safe_rmm.env.noise``), alone and in the environment."""

from __future__ import annotations

import numpy as np
import pytest

import safe_rmm
from safe_rmm.env.noise import NOISES, NoiseConfig, make_noise

MODELS = ("none", "rand", "err_t", "err_v")
# CAV world indices deliberately not 0..n_cav-1, so that an own-row mix-up shows.
OBSERVERS = np.array([4, 1, 6])
N = 8
DT = 0.05
TIMES = np.round(np.arange(0.0, 12.0, DT), 10)


def _model(name: str, seed: int = 0, cfg: NoiseConfig | None = None, observers=OBSERVERS, n=N):
    model = make_noise(name, cfg or NoiseConfig())
    model.reset(np.random.default_rng(seed), observers, n)
    return model


def _others(observers, n):
    """(n_cav, n) True where the vehicle is not the observer itself."""
    mask = np.ones((len(observers), n), dtype=bool)
    mask[np.arange(len(observers)), observers] = False
    return mask


def _episode(model, times=TIMES):
    return np.stack([model.error(float(t)) for t in times])  # (T, n_cav, n, 4)


# ------------------------------------------------------------------------------------- registry
def test_registry_holds_the_spec_models():
    # the adversaries: test_adversarial_noise (adv_ctrl), test_policy_attack (adv_policy)
    assert set(NOISES) == set(MODELS) | {"adv_ctrl", "adv_policy"}
    for name in MODELS:
        model = make_noise(name, NoiseConfig())
        assert isinstance(model, NOISES[name])
        assert model.name == name


def test_unknown_model_is_rejected_by_name():
    with pytest.raises(ValueError, match="gaussian"):
        make_noise("gaussian", NoiseConfig())
    with pytest.raises(ValueError, match="noise"):  # not a TypeError for a non-name
        make_noise({"rand_bound": [1, 1, 1, 1]}, NoiseConfig())


@pytest.mark.parametrize("name", MODELS)
def test_shape_and_ego_is_exact(name):
    model = _model(name, seed=3)
    errs = _episode(model)
    assert errs.shape == (len(TIMES), len(OBSERVERS), N, 4)
    assert np.all(np.isfinite(errs))
    own = errs[:, np.arange(len(OBSERVERS)), OBSERVERS]
    assert np.all(own == 0.0), f"{name}: the ego row of some observer is perturbed"


@pytest.mark.parametrize("name", MODELS)
def test_within_the_declared_bound(name):
    cfg = NoiseConfig()
    for seed in range(5):
        errs = _episode(_model(name, seed=seed, cfg=cfg))
        assert np.abs(errs).max() <= cfg.bound(name) + 1e-12


def test_none_is_zero():
    assert np.all(_episode(_model("none")) == 0.0)


# ----------------------------------------------------------------------------------------- rand
def test_rand_bounds_per_component_and_coverage():
    bound = (1.0, 2.0, 3.0, 0.5)  # anisotropic: a component mix-up breaks the bound
    cfg = NoiseConfig(rand_bound=bound)
    errs = _episode(_model("rand", seed=1, cfg=cfg))
    others = errs[:, _others(OBSERVERS, N)]  # (T, m, 4)
    b = np.asarray(bound)
    assert np.all(np.abs(others) <= b)
    # uniform on the whole box: reaches close to both ends of every component
    assert np.all(others.max(axis=(0, 1)) > 0.97 * b)
    assert np.all(others.min(axis=(0, 1)) < -0.97 * b)
    assert np.all(others != 0.0)


def test_rand_mean_is_zero_and_spread_is_uniform():
    cfg = NoiseConfig()
    errs = _episode(_model("rand", seed=2, cfg=cfg), np.arange(2000) * DT)
    others = errs[:, _others(OBSERVERS, N)].reshape(-1, 4)
    b = np.asarray(cfg.rand_bound)
    se = b / np.sqrt(3 * len(others))
    assert np.all(np.abs(others.mean(axis=0)) < 5 * se)
    # variance of U(-b, b) is b^2 / 3
    np.testing.assert_allclose(others.var(axis=0), b**2 / 3, rtol=0.03)


def test_rand_is_fresh_every_tick_and_per_observer():
    errs = _episode(_model("rand", seed=4), TIMES[:3])
    others = _others(OBSERVERS, N)
    assert np.all(errs[0][others] != errs[1][others])
    # a vehicle that is no observer: each CAV draws its own error for it
    j = 0
    assert j not in OBSERVERS
    assert not np.allclose(errs[0, 0, j], errs[0, 1, j])


# ---------------------------------------------------------------------------------------- err_t
def test_err_t_window():
    cfg = NoiseConfig()
    lo, hi = cfg.err_t_start
    T = cfg.err_t_duration
    starts = []
    for seed in range(40):
        model = _model("err_t", seed=seed, cfg=cfg)
        errs = _episode(model)
        others = _others(OBSERVERS, N)
        on = np.array([np.any(e != 0.0) for e in errs])
        assert on.any(), "err_t never active in a 12 s episode"
        first, last = TIMES[on][0], TIMES[on][-1]
        # one contiguous window, starting inside err_t_start, lasting T
        assert np.all(on[(TIMES >= first) & (TIMES <= last)])
        assert lo - 1e-9 <= first < hi + DT
        assert T - DT - 1e-9 <= last - first < T + 1e-9
        # inside: every other vehicle, every component perturbed; outside: nothing
        for e, active in zip(errs, on, strict=True):
            if active:
                assert np.all(e[others] != 0.0)
        assert np.all(errs[~on] == 0.0)
        starts.append(first)
    # the start is drawn per episode, across the configured range
    assert max(starts) - min(starts) > 0.5 * (hi - lo)


def test_err_t_window_edges_are_half_open():
    cfg = NoiseConfig(err_t_start=(3.0, 3.0), err_t_duration=2.0)
    model = _model("err_t", cfg=cfg)
    assert np.all(model.error(3.0 - 1e-6) == 0.0)
    assert np.any(model.error(3.0) != 0.0)
    assert np.any(model.error(5.0 - 1e-6) != 0.0)
    assert np.all(model.error(5.0) == 0.0)


def test_err_t_magnitudes_signs_and_mean():
    cfg = NoiseConfig()
    lo, hi = cfg.target_magnitude
    jit = cfg.target_jitter
    model = _model("err_t", seed=5, cfg=cfg)
    times = TIMES[[model.error(float(t)).any() for t in TIMES]]
    errs = _episode(model, times)
    others = _others(OBSERVERS, N)
    vals = errs[:, others]  # (T, m, 4)
    assert np.all((np.abs(vals) >= lo - jit) & (np.abs(vals) <= hi + jit))
    # the sign of each (vehicle, component) is fixed for the whole window
    assert np.all(np.sign(vals) == np.sign(vals[0]))
    # both signs occur (random sign per episode)
    assert (vals[0] > 0).any() and (vals[0] < 0).any()
    # jitter around e0 averages out: |mean| in [lo, hi]
    mean = np.abs(vals.mean(axis=0))
    se = jit / np.sqrt(3 * len(times))
    assert np.all((mean > lo - 5 * se) & (mean < hi + 5 * se))


@pytest.mark.parametrize("name", ["err_t", "err_v"])
def test_same_vehicle_same_error_for_every_observer(name):
    model = _model(name, seed=6)
    for t in (0.0, 3.9, 4.0, 6.5, 8.95):
        err = model.error(t)
        for j in range(N):
            rows = [k for k, o in enumerate(OBSERVERS) if o != j]
            for k in rows[1:]:
                np.testing.assert_array_equal(err[k, j], err[rows[0], j])


# ---------------------------------------------------------------------------------------- err_v
def _support(errs):
    """(n,) True for vehicles perturbed for some observer, from an (n_cav, n, 4) error."""
    return np.any(errs != 0.0, axis=(0, 2))


def test_err_v_subset_and_signs_fixed_within_episode():
    cfg = NoiseConfig()
    lo, hi = cfg.target_magnitude
    jit = cfg.target_jitter
    model = _model("err_v", seed=7, cfg=cfg)
    errs = _episode(model)
    others = _others(OBSERVERS, N)
    subset = _support(errs[0])
    assert subset.sum() == round(cfg.err_v_fraction * N)
    for e in errs:
        assert np.array_equal(_support(e), subset)
        in_v = others & subset[None, :]
        assert np.all(e[in_v] != 0.0)  # all components of a vehicle in V, for every observer
        assert np.all(e[~in_v] == 0.0)
        assert np.all((np.abs(e[in_v]) >= lo - jit) & (np.abs(e[in_v]) <= hi + jit))
        assert np.all(np.sign(e[in_v]) == np.sign(errs[0][in_v]))
    # per-vehicle error averages to e0 with |e0| in [lo, hi]
    mean = np.abs(errs.mean(axis=0)[others & subset[None, :]])
    se = jit / np.sqrt(3 * len(errs))
    assert np.all((mean > lo - 5 * se) & (mean < hi + 5 * se))


@pytest.mark.parametrize("name", ["err_t", "err_v"])
def test_jitter_is_independent_per_component(name):
    """e ~ U(e0 - 1/2, e0 + 1/2) per component: the deviations from the per-vehicle mean are
    uncorrelated between components and uniform with the configured half-width."""
    cfg = NoiseConfig()
    model = _model(name, seed=12, cfg=cfg)
    times = np.arange(0.0, 60.0, DT)
    errs = _episode(model, times[[model.error(float(t)).any() for t in times]])[:, 0]
    vehicles = np.flatnonzero(np.any(errs[0] != 0.0, axis=1))
    dev = errs[:, vehicles] - errs[:, vehicles].mean(axis=0)  # (T, m, 4)
    assert len(dev) > 80
    for v in range(len(vehicles)):
        corr = np.corrcoef(dev[:, v].T)
        off = corr[~np.eye(4, dtype=bool)]
        assert np.all(np.abs(off) < 0.4), f"components of vehicle {vehicles[v]} move together"
    np.testing.assert_allclose(
        dev.reshape(-1, 4).std(axis=0), cfg.target_jitter / np.sqrt(3), rtol=0.15
    )


def test_err_v_redrawn_across_episodes():
    cfg = NoiseConfig()
    subsets, signs = [], []
    model = make_noise("err_v", cfg)
    rng = np.random.default_rng(8)  # one stream over many episodes, as the env's children are
    for _ in range(50):
        model.reset(np.random.default_rng(rng.integers(2**63)), OBSERVERS, N)
        e = model.error(1.0)
        subsets.append(_support(e))
        if subsets[-1][0]:
            signs.append(np.sign(e[1, 0]))
    subsets = np.array(subsets)
    assert len({s.tobytes() for s in subsets}) > 10
    assert np.all(subsets.any(axis=0)), "some vehicle is never in V"
    assert np.all((~subsets).any(axis=0)), "some vehicle is always in V"
    assert len({s.tobytes() for s in signs}) > 1
    # and the same generator state gives the same episode
    a, b = _model("err_v", seed=11), _model("err_v", seed=11)
    np.testing.assert_array_equal(_support(a.error(0.0)), _support(b.error(0.0)))


def test_err_v_fraction_one_perturbs_everyone():
    errs = _model("err_v", cfg=NoiseConfig(err_v_fraction=1.0)).error(2.0)
    assert np.all(errs[_others(OBSERVERS, N)] != 0.0)


# ------------------------------------------------------------------------------ in the environment
@pytest.mark.parametrize("scenario", ["intersection", "highway"])
@pytest.mark.parametrize("name", MODELS)
def test_perception_error_in_env(scenario, name):
    cfg = NoiseConfig()
    lo, hi = cfg.target_magnitude
    jit = cfg.target_jitter
    env = safe_rmm.make_env(scenario, noise=name, seed=3)
    obs, infos = env.reset()
    n_other = env.n_vehicles - 1
    steps = [infos]
    times = [env.world.time]
    for _ in range(30):
        if not env.agents:
            break
        _, _, _, _, infos = env.step({a: 3 for a in env.agents})  # KL_0: coast, few crashes
        steps.append(infos)
        times.append(env.world.time)
    seen_nonzero = False
    for infos, t in zip(steps, times, strict=True):
        for info in infos.values():
            err = info["perception_error"]
            assert err.shape == (n_other, 4)
            if name == "none":
                assert np.all(err == 0.0)
            elif name == "rand":
                assert np.all(np.abs(err) <= np.asarray(cfg.rand_bound))
            else:
                nz = err[np.any(err != 0.0, axis=1)]
                assert np.all(nz != 0.0), "a perturbed vehicle with an exact component"
                assert np.all((np.abs(nz) >= lo - jit) & (np.abs(nz) <= hi + jit))
            if name == "err_t":
                active = cfg.err_t_start[1] <= t < cfg.err_t_start[0] + cfg.err_t_duration
                if t < cfg.err_t_start[0]:
                    assert np.all(err == 0.0), f"err_t active at t={t}"
                if active:
                    assert np.all(err != 0.0), f"err_t inactive at t={t}"
            seen_nonzero |= bool(np.any(err != 0.0))
        if name in ("err_t", "err_v"):
            _check_same_error_for_all_observers(env, infos)
    assert seen_nonzero == (name != "none")


def _check_same_error_for_all_observers(env, infos):
    """Rows of perception_error skip the ego; map them back to world indices and compare."""
    per_vehicle: dict[int, np.ndarray] = {}
    for agent, info in infos.items():
        own = env.world.cav_idx[env.possible_agents.index(agent)]
        ids = [j for j in range(env.n_vehicles) if j != own]
        for j, row in zip(ids, info["perception_error"], strict=True):
            if j in per_vehicle:
                np.testing.assert_array_equal(row, per_vehicle[j])
            else:
                per_vehicle[j] = row
