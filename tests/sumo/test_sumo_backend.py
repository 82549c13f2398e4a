"""The SUMO co-simulation backend: start, determinism, collisions, presence checks, behaviours."""

from __future__ import annotations

import libsumo
import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

import safe_rmm
from safe_rmm.control.actions import FIRST_LEVEL, KEEP_LANE_MAX
from safe_rmm.control.fused import can_fuse
from safe_rmm.sim.drivers import RUNNER, STOP_GO
from safe_rmm.sumo.backend import SumoWorld
from safe_rmm.sumo.bridge import SumoVehicleLost

SCENARIOS = ("intersection", "highway")
HOLD = FIRST_LEVEL  # lane keeping with zero reference acceleration


def _episode(env, seed: int, action: int = KEEP_LANE_MAX, steps: int | None = None):
    """Observations and rewards of one episode (or its first ``steps`` decisions)."""
    obs, _ = env.reset(seed=seed)
    trace = [obs]
    while env.agents and (steps is None or len(trace) <= steps):
        obs, rewards, _, _, _ = env.step(dict.fromkeys(env.agents, action))
        trace.append((obs, rewards))
    return trace


def _same(a, b) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, tuple | list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return np.array_equal(a, b)


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_backend_starts_like_the_builtin(scenario):
    sumo = safe_rmm.make_env(scenario, seed=0, backend="sumo")
    builtin = safe_rmm.make_env(scenario, seed=0)
    obs_s, _ = sumo.reset(seed=4)
    obs_b, _ = builtin.reset(seed=4)
    assert isinstance(sumo.world, SumoWorld) and sumo.cfg.env.backend == "sumo"
    assert sumo.observation_space("cav_0") == builtin.observation_space("cav_0")
    assert _same(obs_s, obs_b)  # same spawn, same observation
    assert np.array_equal(sumo.state(), builtin.state())
    assert set(libsumo.vehicle.getIDList()) == set(sumo.world.ids)
    assert not can_fuse(sumo.world) and can_fuse(builtin.world)  # SUMO: the generic path
    sumo.step(dict.fromkeys(sumo.agents, KEEP_LANE_MAX))
    assert sumo.sim_time == pytest.approx(sumo.decision_period)
    assert sumo.render().ndim == 3
    sumo.close()


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_seeded_episode_is_deterministic(scenario):
    env = safe_rmm.make_env(scenario, seed=0, backend="sumo", episode_time=4.0)
    first = _episode(env, seed=7)
    other = safe_rmm.make_env(scenario, seed=0, backend="sumo", episode_time=4.0)
    second = _episode(other, seed=7)
    assert len(first) > 5 and _same(first, second)
    other.close()


def test_designed_collision_is_reported_and_nobody_leaves_sumo():
    # one lane: a CAV at full throttle (simple controller) from behind into a 1 m/s HDV
    env = safe_rmm.make_env(
        "highway",
        seed=0,
        backend="sumo",
        n_lanes=1,
        n_cavs=1,
        n_hdvs=1,
        stop_go=False,
        hdv_speed_range=(1.0, 1.0),
        hdv_spawn_range=(45, 45),
        cav_spawn_range=(5, 5),
        episode_time=6.0,
    )
    env.reset(seed=0)
    while env.agents:
        env.step({"cav_0": KEEP_LANE_MAX})
    world = env.world
    assert [(c.i, c.j) for c in world.collisions] == [(0, 1)]
    assert world.collisions[0].rel_speed > 5.0 and world.crashed.all()
    for _ in range(80):  # both brake to a stop and stay, in SUMO too
        world.step(np.zeros((1, 2)), env.cfg.env.control_period)
    assert set(libsumo.vehicle.getIDList()) == {"cav0", "hdv0"}
    assert libsumo.vehicle.getSpeed("hdv0") == 0.0 and world.state[:, 3].max() == 0.0
    env.close()


def test_a_vehicle_removed_from_sumo_raises():
    env = safe_rmm.make_env("highway", seed=0, backend="sumo")
    env.reset(seed=0)
    libsumo.vehicle.remove("hdv1")
    with pytest.raises(SumoVehicleLost, match="hdv1"):
        env.step(dict.fromkeys(env.agents, HOLD))
    env.close()


def test_hdv_reacts_to_a_stopped_cav():
    # an IDM HDV behind a CAV at standstill stops behind it (SUMO sees our CAV)
    env = safe_rmm.make_env(
        "highway",
        seed=0,
        backend="sumo",
        n_lanes=1,
        n_cavs=1,
        n_hdvs=1,
        stop_go=False,
        cav_spawn_range=(60, 60),
        cav_speed_range=(0, 0),
        hdv_spawn_range=(10, 10),
        episode_time=12.0,
    )
    env.reset(seed=0)
    while env.agents:
        env.step({"cav_0": HOLD})
    world = env.world
    assert not world.collisions
    gap = world.state[0, 0] - world.state[1, 0] - world.length[0]
    assert world.state[1, 3] < 0.1 and 0.5 < gap < 4.0  # stopped about IDM's s0 behind


def test_red_light_runners_cross_at_their_speed():
    env = safe_rmm.make_env("intersection", seed=0, backend="sumo")
    env.reset(seed=2)
    runners = env.world.hdv_idx[env.spawn.behaviour == RUNNER]
    v0 = env.world.state[runners, 3].copy()
    for _ in range(40):  # 8 s, CAVs hold their speed
        env.step(dict.fromkeys(env.agents, HOLD))
        if not env.agents:
            break
    for i, v in zip(runners, v0, strict=True):
        if not env.world.crashed[i]:
            assert env.world.state[i, 3] == pytest.approx(v, abs=1e-6)
            assert env.world.s[i] > env.cfg.scenario.arm_length  # past the red stop line


def test_stop_and_go_brakes_holds_and_recovers():
    env = safe_rmm.make_env(
        "highway",
        seed=0,
        backend="sumo",
        n_cavs=1,
        cav_spawn_range=(0, 0),
        stop_go_time_range=(1.0, 1.0),
    )
    env.reset(seed=3)
    k = int(np.flatnonzero(env.spawn.behaviour == STOP_GO)[0])
    i = env.world.hdv_idx[k]
    sg, v_des = env.spawn.stop_go, env.spawn.v_des[k]
    speeds = []
    while env.agents:
        env.step({"cav_0": HOLD})
        speeds.append(env.world.state[i, 3])
    speeds = np.array(speeds)
    assert speeds.min() == pytest.approx(sg.v_stop, abs=1e-6)
    first_low = int(np.argmax(speeds <= sg.v_stop + 1e-6))
    drop = speeds[4] - speeds[first_low]  # from t = 1.0 s, at the capped braking rate
    assert drop / ((first_low - 4) * 0.2) == pytest.approx(5.886, rel=0.15)
    assert speeds[-1] > v_des - 0.5


def test_two_sumo_envs_in_one_process_may_not_interleave():
    a = safe_rmm.make_env("highway", seed=0, backend="sumo")
    b = safe_rmm.make_env("highway", seed=0, backend="sumo")
    a.reset(seed=0)
    b.reset(seed=0)
    with pytest.raises(RuntimeError, match="one simulation per process"):
        a.step(dict.fromkeys(a.agents, KEEP_LANE_MAX))
    b.step(dict.fromkeys(b.agents, KEEP_LANE_MAX))
    b.close()


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_parallel_api(scenario):
    env = safe_rmm.make_env(scenario, noise="rand", seed=0, backend="sumo")
    parallel_api_test(env, num_cycles=60)
    env.close()


def test_sumo_lane_changes_with_mobil_update_our_lanes():
    # drivers.mobil switches SUMO's lane-change model on: an HDV behind the stop-and-go vehicle
    # changes lane, smoothly, and our world follows it onto the new lane
    env = safe_rmm.make_env(
        "highway",
        seed=0,
        backend="sumo",
        mobil=True,
        n_lanes=2,
        n_hdvs=4,
        hdv_spawn_range=(45, 100),
        n_cavs=1,
        cav_spawn_range=(0, 0),
        stop_go_time_range=(0.5, 1.0),
    )
    env.reset(seed=3)
    world = env.world
    lanes0 = world.lane[world.hdv_idx].copy()
    ys = []
    while env.agents:
        env.step({"cav_0": HOLD})
        ys.append(world.state[world.hdv_idx, 1].copy())
    changed = world.lane[world.hdv_idx] != lanes0
    assert changed.sum() == 1 and not world.collisions
    y = np.array(ys)[:, changed][:, 0]
    lane_width = env.cfg.scenario.lane_width
    assert np.isclose(y[-1], world.lane[world.hdv_idx][changed][0] * lane_width)
    assert np.abs(np.diff(y)).max() < 0.4  # a lateral move over seconds, not a jump
    assert abs(world.d[world.hdv_idx][changed][0]) < 1e-6
