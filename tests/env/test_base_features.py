"""The observation's base block (``safe_rmm.env.base_features``): ``observe`` on hand-made
scenes (self excluded, nearest first, the ego frame), ``noise_scale`` sound for its features, and
``ego_features`` against the world it reads."""

from __future__ import annotations

import numpy as np
import pytest

from safe_rmm.env.base_features import ego_features, observe
from safe_rmm.env.observation import N_EGO, PER_OTHER, ObservationConfig, n_base, noise_scale


def _scene(rng, n_cav=2, n=6):
    pos = rng.uniform(-30, 30, (n, 2))
    vel = rng.uniform(-10, 10, (n, 2))
    truth = np.concatenate([pos, vel], axis=1)
    ego_index = np.arange(n_cav)
    perceived = np.repeat(truth[None], n_cav, axis=0)
    is_hdv = (np.arange(n) >= n_cav).astype(float)
    extra = rng.normal(size=(n_cav, N_EGO))
    return truth, ego_index, perceived, is_hdv, extra


def test_noise_scale_maps_a_unit_error_to_the_right_features():
    """Perturbing one perceived component of one vehicle by e changes exactly the matching
    feature of that vehicle's slot, by e * noise_scale, and nothing else."""
    cfg = ObservationConfig(n_neighbours=4, pos_scale=40.0, vel_scale=25.0, sense_range=1000.0)
    scale = noise_scale(cfg).astype(np.float64)
    rng = np.random.default_rng(3)
    truth, ego_index, perceived, is_hdv, extra = _scene(rng)
    # spread along a line: distance gaps of ~10 m, so a unit error never reorders neighbours
    truth[:, 0] = 12.0 * np.arange(len(truth)) ** 1.5
    truth[:, 1] = rng.uniform(-2, 2, len(truth))
    perceived = np.repeat(truth[None], len(ego_index), axis=0)
    base = observe(cfg, truth[ego_index], ego_index, perceived, is_hdv, extra).astype(np.float64)
    eps = 1.0  # a unit error
    skipped = 0
    for obs_k in range(len(ego_index)):
        for j in range(len(truth)):
            if j == ego_index[obs_k]:
                continue
            for c in range(4):
                p = perceived.copy()
                p[obs_k, j, c] += eps
                new = observe(cfg, truth[ego_index], ego_index, p, is_hdv, extra)
                diff = new.astype(np.float64) - base
                # only observer obs_k changes
                other = [i for i in range(len(ego_index)) if i != obs_k]
                np.testing.assert_array_equal(diff[other], 0.0)
                changed = np.flatnonzero(np.abs(diff[obs_k]) > 1e-7)
                # j's slot: where presence is set and dx, dy match j's relative position
                rel = perceived[obs_k, j] - truth[ego_index[obs_k]]
                slots = base[obs_k, N_EGO:].reshape(-1, PER_OTHER)
                hit = np.flatnonzero(
                    np.all(
                        np.isclose(
                            slots[:, 1:5],
                            np.r_[rel[:2] / cfg.pos_scale, rel[2:] / cfg.vel_scale],
                            atol=1e-6,
                        ),
                        axis=1,
                    )
                )
                if len(hit) == 0:
                    assert len(changed) == 0  # j not among the k nearest
                    skipped += 1
                    continue
                assert len(hit) == 1
                feat = N_EGO + PER_OTHER * hit[0] + 1 + c
                assert list(changed) == [feat]
                assert diff[obs_k, feat] == pytest.approx(eps * scale[feat], rel=1e-5)
    assert skipped == 4 * len(ego_index)  # one vehicle beyond the k nearest per observer


def test_observe_excludes_self_and_orders_by_distance():
    cfg = ObservationConfig(n_neighbours=5, sense_range=1000.0)
    rng = np.random.default_rng(4)
    truth, ego_index, perceived, is_hdv, extra = _scene(rng, n_cav=2, n=4)
    out = observe(cfg, truth[ego_index], ego_index, perceived, is_hdv, extra)
    assert out.shape == (2, n_base(cfg)) and out.dtype == np.float32
    np.testing.assert_allclose(out[:, :N_EGO], extra, rtol=1e-6)
    for k in range(2):
        slots = out[k, N_EGO:].reshape(5, PER_OTHER)
        assert slots[:, 0].tolist() == [1, 1, 1, 0, 0]
        np.testing.assert_array_equal(slots[3:], 0.0)
        d = np.hypot(slots[:3, 1], slots[:3, 2]) * cfg.pos_scale
        others = [j for j in range(4) if j != ego_index[k]]
        want = np.sort(np.hypot(*(truth[others, :2] - truth[ego_index[k], :2]).T))
        np.testing.assert_allclose(d, want, rtol=1e-5)
        assert slots[:3, 5].sum() == is_hdv[others].sum()


def test_ego_frame_turns_offsets_into_the_ego_heading():
    cfg = ObservationConfig(n_neighbours=5, frame="ego", lat_scale=5.0, sense_range=1000.0)
    rng = np.random.default_rng(5)
    truth, ego_index, perceived, is_hdv, extra = _scene(rng)
    heading = rng.uniform(-np.pi, np.pi, len(ego_index))
    extra[:, 6], extra[:, 7] = np.cos(heading), np.sin(heading)
    got = observe(cfg, truth[ego_index], ego_index, perceived, is_hdv, extra)
    world = observe(
        cfg.model_copy(update={"frame": "world"}),
        truth[ego_index],
        ego_index,
        perceived,
        is_hdv,
        extra,
    )
    for k, h in enumerate(heading):
        c, s = np.cos(h), np.sin(h)
        a = got[k, N_EGO:].reshape(-1, PER_OTHER).astype(np.float64)
        w = world[k, N_EGO:].reshape(-1, PER_OTHER).astype(np.float64)
        dx, dy = w[:, 1] * cfg.pos_scale, w[:, 2] * cfg.pos_scale
        np.testing.assert_allclose(a[:, 1], (c * dx + s * dy) / cfg.pos_scale, atol=1e-5)
        np.testing.assert_allclose(a[:, 2], (-s * dx + c * dy) / cfg.lat_scale, atol=1e-5)
        np.testing.assert_allclose(a[:, [0, 5]], w[:, [0, 5]])


def test_ego_frame_noise_scale_encloses_every_error_in_the_box():
    """A perceived error with |w|_inf <= e moves each ego-frame feature by <= e * noise_scale."""
    cfg = ObservationConfig(n_neighbours=4, frame="ego", sense_range=1000.0)
    scale = noise_scale(cfg)[: n_base(cfg)].astype(np.float64)
    rng = np.random.default_rng(7)
    truth, ego_index, perceived, is_hdv, extra = _scene(rng)
    truth[:, 0] = 12.0 * np.arange(len(truth)) ** 1.5  # no reordering under a unit error
    truth[:, 1] = rng.uniform(-2, 2, len(truth))
    perceived = np.repeat(truth[None], len(ego_index), axis=0)
    heading = rng.uniform(-np.pi, np.pi, len(ego_index))
    extra[:, 6], extra[:, 7] = np.cos(heading), np.sin(heading)
    base = observe(cfg, truth[ego_index], ego_index, perceived, is_hdv, extra).astype(float)
    for _ in range(50):
        err = rng.choice([-1.0, 1.0], perceived.shape)  # box vertices, e = 1
        new = observe(cfg, truth[ego_index], ego_index, perceived + err, is_hdv, extra)
        assert np.all(np.abs(new - base) <= scale + 1e-5)


# ---------------------------------------------------------------------------------- ego_features
def _ego_world():
    """Two CAVs (world rows 0, 1; the second past its destination and its stop line, changing
    lanes, heading +y) and an HDV (row 2), with their Frenet values and lane facts."""
    state = np.array(
        [
            [0.0, 0.0, 0.0, 10.0, 1.5, 0.0],
            [0.0, 0.0, np.pi / 2, 5.0, -2.0, 0.0],
            [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        ]
    )
    s, d = np.array([30.0, 120.0, 7.0]), np.array([0.5, -1.75, 0.0])
    lane, cav_idx = np.array([0, 1, 0]), np.array([0, 1])
    start_s, dest_s = np.array([10.0, 20.0]), np.array([110.0, 100.0])
    changing = np.array([False, True])
    speed_limit, stop_s = np.array([15.0, 10.0]), np.array([80.0, 90.0])
    return state, s, d, lane, cav_idx, start_s, dest_s, changing, speed_limit, stop_s


def test_ego_features_read_the_world_in_the_documented_order():
    """Progress clipped to [0, 1], remaining distance / 100 m, v / the lane's limit, vx, vy over
    ``vel_scale``, a / a_max, cos, sin psi, d / lane width, the change flag, the distance to the
    stop line over ``pos_scale`` (0 past it) and the elapsed share of the episode."""
    out = ego_features(*_ego_world(), True, 3.5, 50.0, 20.0, 3.0, 0.25)
    assert out.shape == (2, N_EGO)
    want0 = [0.2, 0.8, 10.0 / 15.0, 0.5, 0.0, 0.5, 1.0, 0.0, 0.5 / 3.5, 0.0, 1.0, 0.25]
    np.testing.assert_allclose(out[0], want0, rtol=1e-12, atol=1e-15)
    want1 = [1.0, -0.2, 0.5, 0.0, 0.25, -2.0 / 3.0, 0.0, 1.0, -0.5, 1.0, 0.0, 0.25]
    np.testing.assert_allclose(out[1], want1, rtol=1e-12, atol=1e-15)


def test_ego_features_without_a_signal_have_no_stop_line():
    """Without a signal the stop-line column is 0 (negative control: with one, CAV 0 50 m before
    its stop line reads 1); every other column is the same."""
    world = _ego_world()
    with_signal = ego_features(*world, True, 3.5, 50.0, 20.0, 3.0, 0.25)
    without = ego_features(*world, False, 3.5, 50.0, 20.0, 3.0, 0.25)
    assert with_signal[0, 10] == 1.0
    np.testing.assert_array_equal(without[:, 10], 0.0)
    others = [c for c in range(N_EGO) if c != 10]
    np.testing.assert_array_equal(without[:, others], with_signal[:, others])
