"""The robust MPC's action mask: a lane change is offered exactly when the controller would start
it, i.e. when its first control tick does not find the target lane unsafe (under every noise
model, so also for perturbed views)."""

from __future__ import annotations

import numpy as np
import pytest

import safe_rmm
from safe_rmm.control.actions import CHANGE_LANE_LEFT, CHANGE_LANE_RIGHT, KEEP_LANE_MAX
from safe_rmm.control.registry import make_controller


def _env(noise: str, name: str = "robust_mpc"):
    plain = safe_rmm.make_env("highway", noise=noise)
    return safe_rmm.make_env("highway", noise=noise, controller=make_controller(name, plain.cfg))


def _unsafe_at_first_tick(env, seed: int, k: int, act: int, steps: int) -> bool:
    """Replay ``steps`` keep-lane decisions from ``seed``, then let CAV ``k`` take ``act``
    whatever its mask says: whether the controller found the target lane unsafe at the first
    control tick after it (and so held the change)."""
    env.reset(seed=seed)
    for _ in range(steps):
        env.step({a: KEEP_LANE_MAX for a in env.agents})
    acts = {a: KEEP_LANE_MAX for a in env.agents}
    acts[f"cav_{k}"] = act
    seen = []
    ctrl = env.controller
    orig = ctrl.target_lane_unsafe

    def spy(scene, kk, sel, pd=None):
        out = orig(scene, kk, sel, pd)
        if kk == k and len(seen) == 0:
            seen.append(out)
        return out

    ctrl.target_lane_unsafe = spy
    env.check_masks = False  # send it even where the mask refuses it
    try:
        env.step(acts)
    finally:
        del ctrl.target_lane_unsafe
        env.check_masks = True
    assert seen, "the change was not under way at the first tick"
    return seen[0]


@pytest.mark.parametrize("noise", ["none", "err_t"])
def test_offered_changes_start_and_masked_ones_would_wait(noise):
    env = _env(noise)
    offered = refused = 0
    for seed in range(6):
        for steps in (0, 10):
            obs, _ = env.reset(seed=seed)
            for _ in range(steps):
                obs, *_ = env.step({a: KEEP_LANE_MAX for a in env.agents})
            masks = {a: o["action_mask"].copy() for a, o in obs.items()}
            base = {a: env.planner.mask(env.world, int(a[-1])) for a in obs}
            for agent, mask in masks.items():
                k = int(agent[-1])
                for act in (CHANGE_LANE_LEFT, CHANGE_LANE_RIGHT):
                    if not base[agent][act]:
                        assert not mask[act]  # never offers what the planner refuses
                        continue
                    unsafe = _unsafe_at_first_tick(env, seed, k, act, steps)
                    assert unsafe != bool(mask[act]), (seed, steps, agent, act)
                    offered += int(mask[act])
                    refused += int(not mask[act])
    assert offered > 0 and refused > 0  # both branches were exercised


def test_throttle_actions_are_never_masked():
    env = _env("none")
    for seed in range(4):
        obs, _ = env.reset(seed=seed)
        for o in obs.values():
            assert o["action_mask"][KEEP_LANE_MAX] and o["action_mask"][3:].all()


def test_the_nonlinear_peer_masks_the_same_changes():
    qp, nlp = _env("none"), _env("none", "nonlinear_mpc")
    for seed in range(3):
        a, _ = qp.reset(seed=seed)
        b, _ = nlp.reset(seed=seed)
        for agent in a:
            assert np.array_equal(a[agent]["action_mask"], b[agent]["action_mask"])
