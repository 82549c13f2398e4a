"""RULE baseline: the policy on hand-made scenes (red-light runner, MOBIL, masks) and a
closed-loop comparison with keep_lane_max on the intersection (simple controller); the
sequencing decisions by hand are tests/baselines/test_sequencing.py."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

import safe_rmm
from safe_rmm.baselines.rule import RulePolicy
from safe_rmm.baselines.scripted import KeepLaneMax
from safe_rmm.control.actions import CHANGE_LANE_LEFT, FIRST_LEVEL, KEEP_LANE_MAX


# ------------------------------------------------------------------ the policy on hand-made scenes
def scene(scenario: str, vehicles, mask=None):
    """A stand-in env: ``vehicles`` = [(lane, s, v, kind)], CAVs first, perceived exactly."""
    env = safe_rmm.make_env(scenario, seed=0)
    road = env.layout.road
    state = np.zeros((len(vehicles), 6))
    for j, (lane, s, v, _) in enumerate(vehicles):
        ln = road.lanes[lane]
        state[j, :2], state[j, 2], state[j, 3] = ln.position(s), ln.heading(s), v
    kind = np.array([k for *_, k in vehicles])
    cav_idx = np.flatnonzero(kind == 0)
    truth = np.c_[
        state[:, :2], state[:, 3] * np.cos(state[:, 2]), state[:, 3] * np.sin(state[:, 2])
    ]
    world = SimpleNamespace(
        state=state,
        kind=kind,
        cav_idx=cav_idx,
        lane=np.array([v[0] for v in vehicles]),
        s=np.array([v[1] for v in vehicles], dtype=float),
    )
    fake = SimpleNamespace(
        world=world,
        perceived=np.repeat(truth[None], len(cav_idx), 0),
        layout=env.layout,
        cfg=env.cfg,
        possible_agents=[f"cav_{k}" for k in range(len(cav_idx))],
    )
    mask = np.ones(8, dtype=np.int8) if mask is None else np.asarray(mask, dtype=np.int8)
    return RulePolicy(fake), {a: {"action_mask": mask} for a in fake.possible_agents}


S0_STRAIGHT, E0_STRAIGHT = 0, 4  # they cross at s = 93.75 on S0 and 90.25 on E0


def test_policy_goes_first_or_yields_to_a_red_light_runner():
    far = [(S0_STRAIGHT, 60.0, 10.0, 0), (E0_STRAIGHT, 0.0, 10.0, 1)]
    pol, obs = scene("intersection", far)
    assert pol.act(obs) == {"cav_0": KEEP_LANE_MAX}
    near = [(S0_STRAIGHT, 60.0, 10.0, 0), (E0_STRAIGHT, 60.0, 10.0, 1)]
    pol, obs = scene("intersection", near)
    assert pol.act(obs)["cav_0"] >= FIRST_LEVEL  # yields with a throttle level
    gone = [(S0_STRAIGHT, 60.0, 10.0, 0), (E0_STRAIGHT, 110.0, 10.0, 1)]  # HDV past the point
    pol, obs = scene("intersection", gone)
    assert pol.act(obs) == {"cav_0": KEEP_LANE_MAX}


def test_mobil_takes_the_free_faster_lane():
    # lane 1 blocked by a slow HDV ahead; lane 0 blocked alongside; lane 2 (left) free
    vehicles = [(1, 100.0, 12.0, 0), (1, 118.0, 6.0, 1), (0, 100.0, 8.0, 1)]
    pol, obs = scene("highway", vehicles)
    assert pol.act(obs) == {"cav_0": CHANGE_LANE_LEFT}
    # masked: lane changes unavailable -> a throttle level (the slow leader caps it)
    no_change = [1, 0, 0, 1, 1, 1, 1, 1]
    pol, obs = scene("highway", vehicles, no_change)
    assert pol.act(obs)["cav_0"] >= FIRST_LEVEL
    # a fast HDV close behind in the left lane: no safe gap, so no change to the left
    blocked = vehicles + [(2, 92.0, 15.0, 1)]
    pol, obs = scene("highway", blocked)
    assert pol.act(obs)["cav_0"] != CHANGE_LANE_LEFT
    # free road: keep the lane at full throttle
    pol, obs = scene("highway", [(1, 100.0, 12.0, 0), (0, 160.0, 8.0, 1)])
    assert pol.act(obs) == {"cav_0": KEEP_LANE_MAX}


def test_only_allowed_actions_are_returned():
    rng = np.random.default_rng(1)
    env = safe_rmm.make_env("highway", seed=3)
    obs, _ = env.reset(seed=3)
    pol = RulePolicy(env)
    for _ in range(30):
        for ob in obs.values():  # a random subset of what the env allows (it refuses more)
            real = ob["action_mask"]
            mask = ((rng.random(8) < 0.4) & (real > 0)).astype(np.int8)
            mask[rng.choice(np.flatnonzero(real))] = 1
            ob["action_mask"] = mask
        acts = pol.act(obs)
        assert all(obs[a]["action_mask"][u] for a, u in acts.items())
        obs, *_ = env.step(acts)
        if not env.agents:
            break


# ------------------------------------------------------------------------------ closed loop
def cav_collisions(policy_of, seeds, controller=None) -> tuple[int, int]:
    """(collision onsets involving a CAV, episodes with one) over ``seeds``."""
    total = episodes = 0
    for seed in seeds:
        env = safe_rmm.make_env(
            "intersection", seed=seed, controller=controller() if controller else None
        )
        obs, _ = env.reset(seed=seed)
        policy = policy_of(env)
        policy.reset(seed)
        while env.agents:
            acts = policy.act(obs)
            assert all(obs[a]["action_mask"][u] for a, u in acts.items())
            obs, *_ = env.step(acts)
        cav = set(env.world.cav_idx.tolist())
        n = sum(1 for c in env.world.collisions if c.i in cav or c.j in cav)
        total, episodes = total + n, episodes + (n > 0)
    return total, episodes


def test_rule_collides_far_less_than_keep_lane_max_on_the_intersection():
    """Measured (30 seeds, simple controller): keep_lane_max 46 onsets in 25 episodes, RULE 26
    in 18. The throttle levels cannot brake (KL_0 holds the speed) and the simple controller
    ignores other vehicles, so yielding means holding the speed: many conflicts set up by the
    scenario cannot be avoided at this level; the MPC-CBF does the braking."""
    klm, klm_eps = cav_collisions(lambda env: KeepLaneMax(), range(30))
    rule, rule_eps = cav_collisions(RulePolicy, range(30))
    print(
        f"\nCAV collisions over 30 seeds: keep_lane_max {klm} ({klm_eps} episodes), "
        f"RULE {rule} ({rule_eps} episodes)"
    )
    assert klm >= 20  # the scenario really contains conflicts
    assert rule <= 0.75 * klm


@pytest.mark.slow
def test_rule_with_robust_mpc_has_no_collisions():
    mpc = pytest.importorskip("safe_rmm.control.mpc")
    rule, _ = cav_collisions(RulePolicy, range(5), controller=mpc.RobustMpcCbf)
    assert rule == 0
