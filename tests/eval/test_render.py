"""Safety ellipses in rendered frames, and the conflict-episode GIF."""

from __future__ import annotations

import imageio.v3 as iio
import numpy as np
import pytest

from safe_rmm.control.barrier import ellipse, worst_barrier
from safe_rmm.control.barrier_config import BarrierConfig
from safe_rmm.env.render import (
    CAPTION_PX,
    CRASH_C,
    ELL_C,
    ELL_FAINT,
    PERC_C,
    ROBUST_C,
    ROBUST_FAINT,
    _view,
    cav_ellipses,
    ellipse_points,
    render_frame,
)
from safe_rmm.eval import episodes as ep_mod
from safe_rmm.eval.envspec import EnvSpec
from safe_rmm.eval.episodes import (
    ConflictProbe,
    _default_label,
    conflict_episode,
    min_cav_distance,
    pick_conflict_seed,
    render_conflict_episode,
)
from safe_rmm.eval.policies import PolicySpec
from safe_rmm.eval.render import render_episode
from safe_rmm.settings import load_config

FULL = PolicySpec("scripted", "keep_lane_max")


def _mask(frame: np.ndarray, *colours) -> np.ndarray:
    return np.any([np.all(frame == np.array(c, dtype=np.uint8), axis=-1) for c in colours], axis=0)


def _rows(env) -> int:
    xmin, xmax, ymin, ymax = _view(env)
    return int(round((ymax - ymin) * 640 / (xmax - xmin)))


def _scene(frame: np.ndarray, env) -> np.ndarray:
    """The scene part of a 640 px frame: below the caption, above the legend."""
    return frame[CAPTION_PX : CAPTION_PX + _rows(env)]


@pytest.fixture(scope="module")
def highway_env():
    env = EnvSpec(load_config("highway"), "none", "simple")()
    env.reset(seed=0)
    return env


def test_ellipse_points_are_the_barrier_zero_level_set():
    case = BarrierConfig().crossing
    centre, theta, v = np.array([3.0, -2.0]), 0.7, 8.0
    s = v + case.v0
    pts = ellipse_points(centre, theta, case.a * s, case.b * s)
    ego = np.array([centre[0], centre[1], theta, v])
    assert ellipse(np.broadcast_to(ego, (len(pts), 4)), pts, theta, case) == pytest.approx(
        0.0, abs=1e-9
    )
    # the inflated curve: the worst case over the epsilon box around each point is b = 0
    box = (1.5, 0.8)
    c, s_ = np.cos(theta), np.sin(theta)
    for q in ellipse_points(centre, theta, case.a * s, case.b * s, inflate=box, n=37):
        dx, dy = q - centre
        ql, qt = c * dx + s_ * dy, -s_ * dx + c * dy  # other's frame position, ego at origin
        b, *_ = worst_barrier(
            0.0,
            0.0,
            v,
            ql - box[0],
            ql + box[0],
            qt - box[1],
            qt + box[1],
            case.a,
            case.b,
            case.v0,
            -1.0,
            0,
        )
        assert b == pytest.approx(0.0, abs=1e-9)


def test_cav_ellipses_use_the_lane_frame_and_ego_speed(highway_env):
    env = highway_env
    world = env.world
    bc = env.cfg.barrier
    for k, i in enumerate(world.cav_idx):
        theta, axes, box = cav_ellipses(env, k)
        lane = world.road.lanes[int(world.lane[i])]
        assert theta == pytest.approx(float(lane.heading(world.s[i])))
        v = world.state[i, 3]
        allowed = {
            (p.a * (v + p.v0), p.b * (v + p.v0))
            for p in (bc.preceding, bc.lane_change, bc.crossing)
        }
        assert all(any(np.allclose(ax, a) for a in allowed) for ax in axes) and axes
        assert box == (0.0, 0.0)  # the simple controller is not robust
        assert cav_ellipses(env, k, robust=True)[2][0] > 0


def test_frame_shows_ellipses_around_the_cavs(highway_env):
    env = highway_env
    on, off = _scene(render_frame(env), env), _scene(render_frame(env, ellipses=False), env)
    assert _mask(off, ELL_C, ELL_FAINT).sum() == 0
    ring = _mask(on, ELL_C, ELL_FAINT)
    assert ring.sum() > 50
    assert _mask(on, ROBUST_C, ROBUST_FAINT).sum() == 0
    assert _mask(_scene(render_frame(env, robust=True), env), ROBUST_C, ROBUST_FAINT).sum() > 50
    # the ellipse passes through its ends along the lane, ahead of and behind each CAV
    xmin, xmax, ymin, ymax = _view(env)
    scale = on.shape[1] / (xmax - xmin)
    world = env.world
    hits = 0
    for k, i in enumerate(world.cav_idx):
        theta, axes, _ = cav_ellipses(env, k)
        for sign in (1.0, -1.0):
            x = world.state[i, 0] + sign * axes[0][0] * np.cos(theta)
            y = world.state[i, 1] + sign * axes[0][0] * np.sin(theta)
            col, row = int((x - xmin) * scale), int((ymax - y) * scale)
            if 2 <= row < on.shape[0] - 2 and 2 <= col < on.shape[1] - 2:
                hits += bool(ring[row - 2 : row + 3, col - 2 : col + 3].any())
    assert hits >= 2


def test_robust_controller_frames_show_the_inflated_set():
    env = EnvSpec(load_config("intersection"), "rand", "robust_mpc")()
    env.reset(seed=1)
    frame = _scene(env.render(), env)  # the env's own render: ellipses on by default
    assert _mask(frame, ELL_C, ELL_FAINT).sum() > 50
    assert _mask(frame, ROBUST_C, ROBUST_FAINT).sum() > 50


def test_min_cav_distance(highway_env):
    world = highway_env.world
    xy = world.state[:, :2]
    ref = min(np.hypot(*(xy[i] - xy[j])) for i in world.cav_idx for j in range(world.n) if j != i)
    assert min_cav_distance(highway_env) == pytest.approx(ref)


def test_pick_prefers_hdv_collisions_then_collisions_then_closeness(monkeypatch):
    probes = [
        ConflictProbe(5, False, 0.5),
        ConflictProbe(6, True, 1.0, False),
        ConflictProbe(7, True, 2.0, True),
        ConflictProbe(8, True, 0.1, True),
    ]
    monkeypatch.setattr(ep_mod, "probe_conflicts", lambda *a, **k: probes)
    assert pick_conflict_seed(None, "none", [5, 6, 7, 8]).seed == 7
    monkeypatch.setattr(ep_mod, "probe_conflicts", lambda *a, **k: probes[:2])
    assert pick_conflict_seed(None, "none", [5, 6]).seed == 6
    monkeypatch.setattr(
        ep_mod,
        "probe_conflicts",
        lambda *a, **k: [
            ConflictProbe(1, False, 4.0),
            ConflictProbe(2, False, 3.0),
            ConflictProbe(3, False, 3.0),
        ],
    )
    assert pick_conflict_seed(None, "none", [1, 2, 3]).seed == 2
    with pytest.raises(ValueError):
        pick_conflict_seed(None, "none", [])


def test_conflict_episode_gif_for_a_tiny_episode(tmp_path):
    cfg = load_config("highway", sets=["scenario.episode_time=1.0"])
    out = tmp_path / "episodes" / "mp_highway.gif"
    res = conflict_episode(cfg, FULL, "simple", [0, 1, 2], out)
    assert res.path == out and out.stat().st_size > 1000
    assert res.seed in (0, 1, 2) and res.probe.seed == res.seed
    frames = iio.imread(out)
    assert frames.shape[0] == res.record.steps + 1 == 6
    assert frames[0].std() > 0
    path = render_conflict_episode(
        cfg, FULL, "simple", [0, 1, 2], tmp_path / "again.gif", noise="none", label="MP"
    )
    assert path.exists()
    assert pick_conflict_seed(cfg, "err_v", [0, 1, 2]).seed == res.seed  # deterministic
    assert _default_label(out) == "MP" and _default_label(tmp_path / "safe_mm_x.gif") == "Safe-MM"
    assert _default_label(tmp_path / "other.gif") == "other"


def test_render_episode_flag_and_env_render_restored(tmp_path):
    cfg = load_config("highway", sets=["scenario.episode_time=0.6"])
    out = render_episode(cfg, "none", FULL, "simple", 0, tmp_path / "plain.gif", ellipses=False)
    frames = iio.imread(out)
    assert frames.shape[0] == 4
    env = EnvSpec(cfg, "none", "simple")()
    from safe_rmm.eval.render import play_frames

    env.reset(seed=0)
    play_frames(env, FULL(env), 0, ellipses=False)
    assert "render" not in vars(env)  # the instance override is removed again


def test_binding_ellipses_are_bold_and_the_others_faint(highway_env):
    env = highway_env
    frame = _scene(render_frame(env), env)
    flags = [cav_ellipses(env, k, with_binding=True)[3] for k in range(len(env.possible_agents))]
    bold, faint = _mask(frame, ELL_C).sum(), _mask(frame, ELL_FAINT).sum()
    assert (bold > 0) == any(any(f) for f in flags)
    assert (faint > 0) == any(not x for f in flags for x in f)


def test_frames_explain_themselves(tmp_path):
    """Caption above, legend below, the observer ringed, a collision ringed in orange."""
    cfg = load_config("intersection")
    env = EnvSpec(cfg, "rand", "simple")()
    env.reset(seed=0)
    scene_rows = _rows(env)
    frame = render_frame(env, caption="keep_lane_max over simple")
    assert frame.shape[0] > CAPTION_PX + scene_rows + 16  # caption bar and legend rows
    assert _mask(frame[CAPTION_PX + scene_rows :], PERC_C).any()  # the legend's swatch
    assert not _mask(frame[CAPTION_PX : CAPTION_PX + scene_rows], CRASH_C).any()
    while env.agents and not env.world.crashed.any():
        env.step({a: 0 for a in env.agents})
    assert env.world.crashed.any(), "seed 0 of full-throttle CAVs collides"
    crashed = render_frame(env)
    assert _mask(crashed[CAPTION_PX : CAPTION_PX + scene_rows], CRASH_C).sum() > 30
    assert _mask(crashed[:CAPTION_PX], CRASH_C).any()  # COLLISION in the caption
