"""The two scenarios: layouts, seeded spawns, config validation, and that conflicts are real."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

import safe_rmm
from safe_rmm.config import ConfigError
from safe_rmm.scenarios import SCENARIOS, Layout, Spawn
from safe_rmm.scenarios.base import arrival_time, check_headway
from safe_rmm.scenarios.highway import HighwayConfig
from safe_rmm.scenarios.intersection import IntersectionConfig
from safe_rmm.sim.collision import overlap_matrix
from safe_rmm.sim.drivers import IDM, STOP_GO
from safe_rmm.sim.dynamics import VehicleConfig

VC = VehicleConfig()
OFF = 50.0  # highway lanes start at x = -50
CONFIGS = {"intersection": IntersectionConfig(), "highway": HighwayConfig()}


@pytest.fixture(scope="module", params=["intersection", "highway"])
def scenario(request):
    name = request.param
    cfg = CONFIGS[name]
    scen = SCENARIOS[name]
    return name, cfg, scen, scen.layout(cfg)


def spawn(scen, cfg, layout, seed) -> Spawn:
    return scen.spawn(cfg, layout, np.random.default_rng(seed), VC)


def test_registry():
    assert set(SCENARIOS) == {"intersection", "highway", "intersection_dense"}
    assert SCENARIOS["intersection"].config_cls is IntersectionConfig
    assert SCENARIOS["highway"].config_cls is HighwayConfig
    for name, cfg in CONFIGS.items():
        assert isinstance(SCENARIOS[name].layout(cfg), Layout)


def test_paper_defaults():
    inter, hwy = IntersectionConfig(), HighwayConfig()
    assert (inter.n_cavs, inter.n_hdvs, inter.episode_time) == (3, 2, 12.0)
    assert (hwy.n_cavs, hwy.n_hdvs, hwy.episode_time) == (3, 3, 15.0)
    assert hwy.n_lanes >= 3 and hwy.hdv_speed_range == (7.0, 9.0) and hwy.stop_go
    lo, hi = inter.hdv_speed_range
    assert lo <= 10.0 <= hi


# ------------------------------------------------------------------------------- spawns
def test_spawns_never_overlap(scenario):
    name, cfg, scen, layout = scenario
    road = layout.road
    for seed in range(200):
        sp = spawn(scen, cfg, layout, seed)
        n = len(sp.state)
        assert sp.state.shape == (n, 6)
        hit = overlap_matrix(sp.state, np.full(n, VC.length), np.full(n, VC.width))
        assert not hit.any(), (name, seed, np.argwhere(hit))
        # every vehicle sits on its lane's centre line, heading along it
        for k in range(n):
            lane = road.lanes[sp.lane[k]]
            s, d = lane.to_frenet(sp.state[k, :2])
            assert abs(float(d)) < 1e-6
            assert np.cos(sp.state[k, 2] - float(lane.heading(s))) == pytest.approx(1.0)
        # bumper-to-bumper clearance of at least spawn_margin between vehicles of one lane
        for a in range(n):
            for b in range(a + 1, n):
                if sp.lane[a] == sp.lane[b]:
                    lane = road.lanes[sp.lane[a]]
                    sa, _ = lane.to_frenet(sp.state[a, :2])
                    sb, _ = lane.to_frenet(sp.state[b, :2])
                    assert abs(float(sa - sb)) - VC.length >= cfg.spawn_margin - 1e-9


def test_same_seed_same_spawn(scenario):
    _, cfg, scen, layout = scenario
    for seed in (0, 1, 12345):
        a, b = spawn(scen, cfg, layout, seed), spawn(scen, cfg, layout, seed)
        for field in ("state", "kind", "lane", "behaviour", "v_des", "dest_s", "start_s"):
            np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
        assert a.stop_go == b.stop_go
        assert a.info == b.info
    states = {spawn(scen, cfg, layout, seed).state.tobytes() for seed in range(20)}
    assert len(states) == 20  # and different seeds give different episodes


def test_env_reset_is_seeded(scenario):
    name, *_ = scenario
    env = safe_rmm.make_env(name, seed=5)
    env.reset()
    first = env.world.state.copy()
    env.reset(seed=5)
    np.testing.assert_array_equal(env.world.state, first)
    env.reset(seed=6)
    assert not np.array_equal(env.world.state, first)
    again = safe_rmm.make_env(name, seed=5)
    again.reset()
    np.testing.assert_array_equal(again.world.state, first)


def test_highway_spawn_contents():
    cfg = HighwayConfig()
    scen = SCENARIOS["highway"]
    layout = scen.layout(cfg)
    assert layout.signal is None
    n_c, n_h = cfg.n_cavs, cfg.n_hdvs
    for seed in range(200):
        sp = spawn(scen, cfg, layout, seed)
        np.testing.assert_array_equal(sp.kind, [0] * n_c + [1] * n_h)
        s = sp.state[:, 0] + OFF
        np.testing.assert_allclose(sp.state[:, 1], sp.lane * cfg.lane_width)
        np.testing.assert_allclose(sp.state[:, 2], 0.0)
        lo, hi = cfg.cav_spawn_range
        assert np.all((s[:n_c] >= OFF + lo) & (s[:n_c] <= OFF + hi))
        lo, hi = cfg.hdv_spawn_range
        assert np.all((s[n_c:] >= OFF + lo) & (s[n_c:] <= OFF + hi))
        assert s[:n_c].max() < s[n_c:].min()  # CAVs behind the HDVs
        v = sp.state[:, 3]
        assert np.all((v[:n_c] >= cfg.cav_speed_range[0]) & (v[:n_c] <= cfg.cav_speed_range[1]))
        assert np.all((v[n_c:] >= cfg.hdv_speed_range[0]) & (v[n_c:] <= cfg.hdv_speed_range[1]))
        np.testing.assert_array_equal(sp.v_des, v[n_c:])  # HDVs keep their spawn speeds
        # distinct lanes while there are enough of them
        assert len(set(sp.lane[:n_c])) == min(n_c, cfg.n_lanes)
        assert len(set(sp.lane[n_c:])) == min(n_h, cfg.n_lanes)
        # exactly one stop-and-go HDV, the rest IDM, with the script drawn from the ranges
        assert sorted(sp.behaviour.tolist()) == sorted([STOP_GO] + [IDM] * (n_h - 1))
        sg = sp.stop_go
        assert cfg.stop_go_time_range[0] <= sg.t_brake <= cfg.stop_go_time_range[1]
        assert cfg.stop_go_hold_range[0] <= sg.hold <= cfg.stop_go_hold_range[1]
        assert (sg.decel, sg.v_stop, sg.reaccel) == (
            cfg.stop_go_decel,
            cfg.stop_go_min_speed,
            cfg.stop_go_reaccel,
        )
        np.testing.assert_allclose(sp.dest_s, OFF + cfg.destination)
        np.testing.assert_allclose(sp.start_s, s[:n_c])


def test_highway_vehicles_may_spawn_side_by_side():
    """Regression: the spawn clearance used to inflate widths by the full 2 m spawn_margin,
    wider than the 1.95 m between neighbours in adjacent 3.75 m lanes, so no two vehicles in
    adjacent lanes ever spawned within length + 2 margin of each other (and only 4 % of the
    attempts succeeded)."""
    cfg = HighwayConfig()
    scen = SCENARIOS["highway"]
    layout = scen.layout(cfg)
    closest = np.inf
    for seed in range(100):
        sp = spawn(scen, cfg, layout, seed)
        for a in range(len(sp.state)):
            for b in range(a + 1, len(sp.state)):
                if abs(int(sp.lane[a]) - int(sp.lane[b])) == 1:
                    closest = min(closest, abs(sp.state[a, 0] - sp.state[b, 0]))
    assert closest < VC.length + 2 * cfg.spawn_margin


def test_highway_without_stop_and_go():
    cfg = HighwayConfig(stop_go=False, n_hdvs=5, n_lanes=4)
    scen = SCENARIOS["highway"]
    layout = scen.layout(cfg)
    assert len(layout.road.lanes) == 4
    for seed in range(20):
        sp = spawn(scen, cfg, layout, seed)
        assert sp.stop_go is None
        assert np.all(sp.behaviour == IDM)
        assert len(sp.state) == cfg.n_cavs + 5


def test_signal_phases():
    cfg = IntersectionConfig()
    layout = SCENARIOS["intersection"].layout(cfg)
    sig, road = layout.signal, layout.road
    assert set(sig.green) | set(sig.red) == set(range(len(road.lanes)))
    assert not set(sig.green) & set(sig.red)
    key_of = {v: k for k, v in layout.index.items()}
    for lid in sig.red:
        assert key_of[lid][0] in cfg.hdv_arms
    assert all(v == cfg.arm_length for v in sig.stop_s.values())


@pytest.mark.parametrize("n_lanes", [1, 2, 3])
@pytest.mark.parametrize("lanes_per_direction", [1, 3])
def test_other_layouts_spawn(n_lanes, lanes_per_direction):
    for name, cfg in [
        ("highway", HighwayConfig(n_lanes=n_lanes, n_cavs=2, n_hdvs=2)),
        ("intersection", IntersectionConfig(lanes_per_direction=lanes_per_direction, n_cavs=4)),
    ]:
        scen = SCENARIOS[name]
        layout = scen.layout(cfg)
        for seed in range(10):
            sp = spawn(scen, cfg, layout, seed)
            n = len(sp.state)
            assert n == cfg.n_cavs + cfg.n_hdvs
            assert not overlap_matrix(sp.state, np.full(n, VC.length), np.full(n, VC.width)).any()


# ------------------------------------------------------------------------ invalid configs
@pytest.mark.parametrize(
    ("cls", "kwargs", "field"),
    [
        (HighwayConfig, {"hdv_speed_range": (9, 7)}, "hdv_speed_range"),
        (HighwayConfig, {"cav_spawn_range": (-1.0, 5.0)}, "cav_spawn_range"),
        (HighwayConfig, {"cav_speed_range": (8.0, 30.0)}, "speed_range"),
        (HighwayConfig, {"destination": 700.0}, "destination"),
        (HighwayConfig, {"n_hdvs": 0}, "n_hdvs"),
        (HighwayConfig, {"n_lanes": 0}, "n_lanes"),
        (HighwayConfig, {"stop_go_hold_range": (3.0, 1.0)}, "stop_go_hold_range"),
        (IntersectionConfig, {"cav_spawn_range": (12.0, 80.0)}, "cav_spawn_range"),
        (IntersectionConfig, {"hdv_speed_range": (11.0, 9.0)}, "hdv_speed_range"),
        (IntersectionConfig, {"cav_arms": ("S", "X")}, "cav_arms"),
        (IntersectionConfig, {"cav_moves": ("u-turn",)}, "cav_moves"),
        (IntersectionConfig, {"destination_after_box": 60.0}, "destination_after_box"),
        (IntersectionConfig, {"cav_speed_range": (6.0, 20.0)}, "cav_speed_range"),
    ],
)
def test_invalid_config_names_the_field(cls, kwargs, field):
    with pytest.raises(ValidationError, match=field):
        cls(**kwargs)
    # and through the environment factory as a ConfigError naming scenario.<field>
    name = cls.model_fields["name"].default
    with pytest.raises(ConfigError, match=field):
        safe_rmm.make_env(name, **kwargs)


def test_unknown_scenario_field_rejected():
    with pytest.raises(ValidationError, match="n_lanez"):
        HighwayConfig(n_lanez=3)


@pytest.mark.parametrize(
    ("name", "kwargs"),
    [
        ("highway", {"n_lanes": 1, "n_cavs": 8, "cav_spawn_range": (5.0, 6.0)}),
        (
            "intersection",
            {
                "lanes_per_direction": 1,
                "n_cavs": 8,
                "cav_arms": ("S",),
                "cav_spawn_range": (12.0, 13.0),
            },
        ),
    ],
)
def test_impossible_spawn_raises_config_error(name, kwargs):
    cfg = SCENARIOS[name].config_cls(**kwargs)
    scen = SCENARIOS[name]
    with pytest.raises(ConfigError, match=r"scenario\.n_cavs"):
        spawn(scen, cfg, scen.layout(cfg), 0)
    with pytest.raises(ConfigError, match=r"scenario\.n_cavs"):
        env = safe_rmm.make_env(name, seed=0, **kwargs)
        env.reset()


def test_arrival_time():
    assert arrival_time(0.0, 5.0, 2.0, 10.0) == 0.0
    # pure acceleration: d = v0 t + a t^2 / 2
    t = arrival_time(20.0, 4.0, 2.0, 100.0)
    assert 4.0 * t + t * t == pytest.approx(20.0)
    # accelerate to v_max in 3 s (21 m), then cruise 29 m more at 10 m/s
    assert arrival_time(50.0, 4.0, 2.0, 10.0) == pytest.approx(3.0 + 2.9)
    # already at v_max
    assert arrival_time(30.0, 10.0, 2.0, 10.0) == pytest.approx(3.0)


# -------------------------------------------------------------------- conflicts happen
def cav_collision_share(name: str, seeds) -> float:
    """Share of episodes in which a CAV collides when every CAV plays KEEP_LANE_MAX under the
    default controller (full throttle to the speed limit, ignoring everyone)."""
    hits = 0
    for seed in seeds:
        env = safe_rmm.make_env(name, seed=seed)
        env.reset()
        steps, limit = 0, int(np.ceil(env.cfg.scenario.episode_time / env.decision_period)) + 1
        while env.agents:
            env.step({a: 0 for a in env.agents})
            steps += 1
            assert steps <= limit, "the episode must end by episode_time"
        cavs = set(env.world.cav_idx.tolist())
        hits += any(c.i in cavs or c.j in cavs for c in env.world.collisions)
    return hits / len(seeds)


@pytest.mark.parametrize("name", ["intersection", "highway"])
def test_ignoring_others_collides_in_a_good_share(name):
    share = cav_collision_share(name, range(40))
    print(f"{name}: CAV collision share with KEEP_LANE_MAX over 40 seeds = {share:.3f}")
    assert share >= 0.3


def test_intersection_conflicts_come_from_runners():
    """In the intersection the conflicts are the crossing runners: with the runners removed the
    same full-throttle CAVs collide far less often."""
    seeds = range(20)
    with_runners = cav_collision_share("intersection", seeds)
    hits = 0
    for seed in seeds:
        env = safe_rmm.make_env("intersection", seed=seed, n_hdvs=0)
        env.reset()
        while env.agents:
            env.step({a: 0 for a in env.agents})
        hits += bool(env.world.collisions)
    assert hits / len(seeds) < with_runners


@pytest.mark.slow
@pytest.mark.parametrize("name", ["intersection", "highway"])
def test_collision_share_100_seeds(name):
    share = cav_collision_share(name, range(100))
    print(f"{name}: CAV collision share with KEEP_LANE_MAX over 100 seeds = {share:.3f}")
    assert share >= 0.3


def test_check_headway_rejects_a_close_follower():
    assert check_headway(["a", "a", "b"], [10.0, 30.0, 12.0], [8.0, 8.0, 8.0], 4.5, 1.0, 1.0)
    assert not check_headway(["a", "a"], [10.0, 20.0], [8.0, 8.0], 4.5, 1.0, 1.0)
