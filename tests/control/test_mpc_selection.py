"""The robust MPC's neighbour selection (control/mpc_selection.py): the selection of one CAV is
its entry in everyone's, the non-robust controller selects with epsilon 0, a change under way
is the planner's offset or an off-centre CAV; and the action mask: a lane change is offered
exactly when the controller would start it, i.e. when its first control tick does not find the
target lane unsafe (under every noise model, so also for perturbed views)."""

from __future__ import annotations

import numpy as np
import pytest

import safe_rmm
from safe_rmm.control.actions import CHANGE_LANE_LEFT, CHANGE_LANE_RIGHT, KEEP_LANE_MAX
from safe_rmm.control.barrier_config import BarrierConfig
from safe_rmm.control.base import Reference
from safe_rmm.control.mpc import RobustMpcCbf
from safe_rmm.control.mpc_model import MpcConfig
from safe_rmm.control.registry import make_controller
from safe_rmm.control.selection_inputs import ON_CENTRE
from tests.control.conftest import crossing_scene, crossing_world, intersection_road

ROAD, INDEX = intersection_road()
CROSSING = [INDEX[("S", 0, "straight")], INDEX[("W", 0, "straight")], INDEX[("N", 0, "left")]]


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


def _signature(sel) -> list[tuple]:
    return [(nb.index, nb.case, nb.z.tolist(), nb.exact, nb.forward) for nb in sel.neighbours]


@pytest.mark.parametrize("intent", [None, [0, 1, 0]])
def test_the_selection_of_one_cav_is_its_entry_in_everyones(intent):
    scene = crossing_scene(crossing_world(CROSSING, [55.0, 58.0, 50.0], [8.0, 7.0, 6.0]), intent)
    ctrl = RobustMpcCbf(barrier=BarrierConfig())
    every = ctrl.selections(scene)
    assert len(every) == 3 and any(sel.neighbours for sel in every)
    for k in range(3):
        one = ctrl.selections(scene, k)
        assert _signature(one) == _signature(every[k]), k
        assert (one.theta, one.hurry) == (every[k].theta, every[k].hurry)


def test_the_non_robust_controller_selects_with_epsilon_zero():
    barrier = BarrierConfig()
    robust = RobustMpcCbf(barrier=barrier)
    assert robust.selection_barrier() is barrier
    plain = RobustMpcCbf(cfg=MpcConfig(robust=False), barrier=barrier).selection_barrier()
    assert plain.epsilon == (0.0, 0.0, 0.0, 0.0) and any(e > 0 for e in barrier.epsilon)
    assert plain.model_dump(exclude={"epsilon"}) == barrier.model_dump(exclude={"epsilon"})


def test_a_change_is_under_way_on_the_planners_offset_or_off_centre():
    scene = crossing_scene(crossing_world(CROSSING[:1], [40.0], [8.0]))
    assert not RobustMpcCbf.changing(scene, 0)
    lane = scene.refs[0].lane
    scene.refs[0] = Reference(lane, 1.0, 15.0, d0=3.5, s0=40.0, length=30.0)
    assert RobustMpcCbf.changing(scene, 0)
    scene.refs[0] = Reference(lane, 1.0, 15.0)
    scene.ego_d[0] = 1.5 * ON_CENTRE
    assert RobustMpcCbf.changing(scene, 0)
    assert not RobustMpcCbf.changing(scene, 0, offset=2.0 * ON_CENTRE)
