"""The optional lane block of the observation (``observation.lane_features``): layout, the
free-distance values on hand-made scenes, soundness of its ``noise_scale`` under bounded
perception errors, and the environment's use of it."""

from __future__ import annotations

import numpy as np

import safe_rmm
from safe_rmm.env.lane_features import lane_features
from safe_rmm.env.observation import (
    LANES,
    PER_LANE,
    ObservationConfig,
    n_base,
    n_features,
    noise_scale,
)

CFG = ObservationConfig(
    lane_features=True, pos_scale=50.0, sense_range=100.0, lane_rear=20.0, lane_horizon=2.0
)


def _one(others, on_lane, lanes=(0, 1, -1), heading=(1.0, 0.0)):
    """Lane block of one ego at the origin driving at 10 m/s along ``heading``; ``others``
    (n - 1, 4) world (x, y, vx, vy), reported on the lanes of ``on_lane`` rows."""
    ego = np.array([[0.0, 0.0, 10.0 * heading[0], 10.0 * heading[1]]])
    perceived = np.concatenate([ego, np.asarray(others, float)])[None]
    on = np.zeros((perceived.shape[1], 3), dtype=bool)
    for j, lns in enumerate(on_lane, start=1):
        on[j, list(lns)] = True
    return lane_features(
        CFG,
        ego,
        np.array([0]),
        np.array([heading], float),
        perceived,
        on,
        np.array([lanes], dtype=np.int64),
    )[0]


def test_layout_and_noise_scale():
    assert ObservationConfig().lane_features  # on by default
    off = ObservationConfig(lane_features=False)
    assert n_features(off) == n_base(off)
    assert n_features(CFG) == n_base(CFG) + LANES * PER_LANE
    scale = noise_scale(CFG)[n_base(CFG) :].reshape(LANES, PER_LANE)
    lip = np.sqrt(2.0) * 5.0 / 50.0  # reach / rear = 5
    np.testing.assert_allclose(scale, [[0.0, lip, 3.0 * lip]] * LANES, rtol=1e-6)


def test_free_distances_on_a_hand_made_scene():
    out = _one(
        [
            [30.0, 0.0, 5.0, 0.0],  # own lane (0), 30 m ahead, 5 m/s slower
            [80.0, 0.0, 10.0, 0.0],  # own lane, farther: not the nearest
            [-10.0, 3.75, 10.0, 0.0],  # left lane (1), 10 m behind: closes it half-way
            [-60.0, 3.75, 10.0, 0.0],
        ],  # left lane, well behind: does not count
        [(0,), (0,), (1,), (1,)],
    )
    np.testing.assert_allclose(
        out,
        [
            1,
            30 / 50,
            20 / 50,  # 30 m, 30 - 2 s * 5 m/s
            1,
            50 / 50,
            50 / 50,  # 100 * 10 / 20
            0,
            0,
            0,
        ],
        rtol=1e-6,
    )  # no right lane


def test_an_empty_lane_is_free_up_to_the_sense_range():
    out = _one([[30.0, 7.5, 0.0, 0.0]], [(2,)], lanes=(0, 1, 2))
    np.testing.assert_allclose(out, [1, 2, 2, 1, 2, 2, 1, 30 / 50, 10 / 50], rtol=1e-6)


def test_the_features_follow_the_ego_heading():
    # the same scene turned by 90 degrees: vehicle ahead along +y
    out = _one([[0.0, 30.0, 0.0, 5.0]], [(0,)], heading=(0.0, 1.0))
    np.testing.assert_allclose(out[:3], [1, 30 / 50, 20 / 50], rtol=1e-6, atol=1e-6)


def test_bounded_errors_stay_inside_the_noise_scale_box():
    """Every error of at most e on (x, y, vx, vy) of the others moves every lane feature by at
    most e * noise_scale: random scenes with vehicles ahead, beside and behind, random errors
    and the box's vertices."""
    rng = np.random.default_rng(7)
    scale = noise_scale(CFG)[n_base(CFG) :].astype(np.float64)
    e = 4.0
    worst = 0.0
    for _ in range(300):
        n = 6
        others = np.column_stack(
            [
                rng.uniform(-40, 110, n),
                rng.choice([0.0, 3.75, -3.75], n),
                rng.uniform(0, 20, n),
                rng.uniform(-1, 1, n),
            ]
        )
        on = [(int(rng.integers(3)),) for _ in range(n)]
        psi = rng.uniform(-0.3, 0.3)
        head = (np.cos(psi), np.sin(psi))
        base = _one(others, on, lanes=(0, 1, 2), heading=head).astype(np.float64)
        for trial in range(8):
            err = (
                rng.choice([-e, e], others.shape) if trial < 4 else rng.uniform(-e, e, others.shape)
            )
            new = _one(others + err, on, lanes=(0, 1, 2), heading=head).astype(np.float64)
            excess = np.abs(new - base) - e * scale
            assert excess.max() <= 1e-5, excess.max()
            worst = max(worst, float((np.abs(new - base) / np.maximum(e * scale, 1e-9)).max()))
    assert worst > 0.5  # the bound is not vacuous: some errors come close to it


def test_environment_observations_carry_the_block():
    env = safe_rmm.make_env("highway", observation={"lane_features": True})
    obs, _ = env.reset(seed=1)
    k0 = n_base(env.cfg.observation)
    for o in obs.values():
        block = o["observation"][k0:].reshape(LANES, PER_LANE)
        assert o["observation"].shape == (n_features(env.cfg.observation),)
        assert block[0, 0] == 1.0  # the ego's own lane exists
        assert ((block[:, 1:] >= 0) & (block[:, 1:] <= 100 / 50 + 1e-6)).all()
    obs, *_ = env.step({a: 0 for a in env.agents})
    assert all(o["observation"].shape == (n_features(env.cfg.observation),) for o in obs.values())
