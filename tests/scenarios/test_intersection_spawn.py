"""The intersection's spawn (``safe_rmm.scenarios.intersection_spawn``): CAVs on the green arms
with their movements, distances, speeds and destinations, runners on the red arms timed at a
CAV, ``cav_moves`` respected, followers a headway behind."""

from __future__ import annotations

import numpy as np
import pytest

from safe_rmm.scenarios import SCENARIOS, Spawn
from safe_rmm.scenarios.base import arrival_time
from safe_rmm.scenarios.intersection import IntersectionConfig, lane_moves
from safe_rmm.sim.drivers import RUNNER
from safe_rmm.sim.dynamics import VehicleConfig

VC = VehicleConfig()


def spawn(scen, cfg, layout, seed) -> Spawn:
    return scen.spawn(cfg, layout, np.random.default_rng(seed), VC)


def test_intersection_spawn_contents():
    cfg = IntersectionConfig()
    scen = SCENARIOS["intersection"]
    layout = scen.layout(cfg)
    road, index = layout.road, layout.index
    key_of = {v: k for k, v in index.items()}
    sig = layout.signal
    n_c, n_h = cfg.n_cavs, cfg.n_hdvs
    timed = 0
    for seed in range(200):
        sp = spawn(scen, cfg, layout, seed)
        np.testing.assert_array_equal(sp.kind, [0] * n_c + [1] * n_h)
        s = np.array(
            [
                float(road.lanes[ln].to_frenet(xy)[0])
                for ln, xy in zip(sp.lane, sp.state[:, :2], strict=True)
            ]
        )
        v = sp.state[:, 3]
        for c in range(n_c):
            arm, i, move = key_of[int(sp.lane[c])]
            assert arm in cfg.cav_arms and move in lane_moves(cfg, i) and move in cfg.cav_moves
            assert int(sp.lane[c]) in sig.green
            dist = cfg.arm_length - s[c]
            assert cfg.cav_spawn_range[0] - 1e-9 <= dist <= cfg.cav_spawn_range[1] + 1e-9
            assert cfg.cav_speed_range[0] <= v[c] <= cfg.cav_speed_range[1]
            lane = road.lanes[int(sp.lane[c])]
            assert sp.dest_s[c] == pytest.approx(
                lane.length - cfg.exit_length + cfg.destination_after_box
            )
            assert sp.start_s[c] == pytest.approx(s[c])
        assert np.all(sp.behaviour == RUNNER)
        np.testing.assert_array_equal(sp.v_des, v[n_c:])
        for h in range(n_h):
            arm, _, move = key_of[int(sp.lane[n_c + h])]
            assert arm == cfg.hdv_arms[h % len(cfg.hdv_arms)] and move == "straight"
            assert int(sp.lane[n_c + h]) in sig.red
            assert cfg.hdv_speed_range[0] <= v[n_c + h] <= cfg.hdv_speed_range[1]
            assert 0.0 <= s[n_c + h] <= cfg.arm_length - 2.0 + 1e-9  # before the stop line
            # a targeted runner reaches its conflict point within conflict_jitter of the CAV
            c = sp.info["runner_targets"][h]
            if c < 0:
                continue
            conflicts = [
                (sc, sh)
                for other, sc, sh in road.conflicts_of(int(sp.lane[c]))
                if other == int(sp.lane[n_c + h])
            ]
            assert conflicts, "the target's lane must conflict with the runner's"
            if not 0.0 < s[n_c + h] < cfg.arm_length - 2.0:
                continue  # spawn position clipped, timing not exact
            t_h = [(sh - s[n_c + h]) / v[n_c + h] for _, sh in conflicts]
            t_c = [arrival_time(sc - s[c], v[c], VC.a_max, cfg.speed_limit) for sc, _ in conflicts]
            assert min(abs(a - b) for a, b in zip(t_h, t_c, strict=True)) <= (
                cfg.conflict_jitter + 1e-6
            )
            timed += 1
    assert timed > 100  # most runners really are timed against a CAV


@pytest.mark.parametrize("moves", [("left",), ("right",), ("straight",), ("left", "right")])
def test_intersection_cav_moves_respected(moves):
    """Regression: a CAV drawn on a lane without any of ``cav_moves`` used to go straight."""
    cfg = IntersectionConfig(cav_moves=moves, lanes_per_direction=3)
    scen = SCENARIOS["intersection"]
    layout = scen.layout(cfg)
    key_of = {v: k for k, v in layout.index.items()}
    seen = set()
    for seed in range(30):
        sp = spawn(scen, cfg, layout, seed)
        for lane in sp.lane[: cfg.n_cavs]:
            seen.add(key_of[int(lane)][2])
    assert seen == set(moves)


def test_intersection_followers_start_a_headway_behind():
    """Regression: two CAVs spawned 7.2 m apart on one approach (S1-right behind S1-straight,
    8.8 and 6.5 m/s) could not brake apart once the front one braked for a runner."""
    cfg = IntersectionConfig()
    scen = SCENARIOS["intersection"]
    layout = scen.layout(cfg)
    road, index = layout.road, layout.index
    approach = {v: k[:2] for k, v in index.items()}
    pairs = 0
    for seed in range(300):
        sp = spawn(scen, cfg, layout, seed)
        s = [
            float(road.lanes[ln].to_frenet(xy)[0])
            for ln, xy in zip(sp.lane, sp.state[:, :2], strict=True)
        ]
        for a in range(len(s)):
            for b in range(len(s)):
                if (
                    a != b
                    and approach[int(sp.lane[a])] == approach[int(sp.lane[b])]
                    and s[a] < s[b]
                ):
                    pairs += 1
                    need = VC.length + cfg.spawn_margin + cfg.spawn_headway * sp.state[a, 3]
                    assert s[b] - s[a] >= need - 1e-9
    assert pairs > 50  # shared approaches do occur
