"""The exact barrier statement (:mod:`safe_rmm.control.barrier`, "What is kept") on episodes
where the true barrier does go negative: every negative value of a barrier the robust
controller keeps, at the truth, falls into one of the documented exceptions
(:mod:`safe_rmm.eval.barrier_audit`), none is unexplained."""

import numpy as np
import pytest

from safe_rmm.control.barrier_config import CASE_NAMES, LANE_REAR
from safe_rmm.control.neighbours import Neighbour, Selection
from safe_rmm.eval.barrier_audit import CLASSES, BarrierAudit, audit
from safe_rmm.eval.envspec import EnvSpec
from safe_rmm.eval.episode import run_episode
from safe_rmm.eval.policies import PolicySpec
from safe_rmm.settings import load_config


def _audited(scenario: str, policy: str, seed: int):
    """(env, negatives, their classes) of one adv_ctrl episode of the scripted ``policy`` over
    the robust MPC on ``scenario``; the episode must not collide."""
    env = EnvSpec(load_config(scenario), "adv_ctrl", "robust_mpc")()
    negatives, collided = audit(env, PolicySpec("scripted", policy)(env), [seed])
    assert collided == 0
    return env, negatives, {n.cls for n in negatives}


@pytest.mark.slow
def test_every_negative_kept_barrier_is_a_documented_exception():
    # adv_ctrl intersection episodes (keep_lane_max) found by the audit with several classes,
    # the spawns inside the safe set, no collision
    env, negatives, found = _audited("intersection", "keep_lane_max", 574372308)
    assert {"fallback", "new", "recovery"} <= found  # the audit sees them
    assert found <= set(CLASSES) - {"unexplained"}, [n for n in negatives if n.cls == "unexplained"]
    within = [n.value for n in negatives if n.cls == "tolerance"]
    assert all(v >= -env.controller.cfg.cbf_tol for v in within)
    # the values once filed under the tolerance: the truth had left its tube (premise b)
    assert "tube" in found, sorted(found)


class _Stub:
    """What :meth:`BarrierAudit._classify` reads of the environment and the controller."""

    def __init__(self, ctrl, time: float) -> None:
        self.controller, self.world = ctrl, type("W", (), {"time": time})()


def _rear_case(prev_scale: float, scale: float):
    """A lane-change rear vehicle 6 m behind the ego, its scale ``prev_scale`` at the tick before
    and ``scale`` now, the pair otherwise as the one-step statement needs it: (audit, selection,
    its neighbours, ego state, truth, this tick's record)."""
    ctrl = EnvSpec(load_config("highway"), "none", "robust_mpc")().controller
    aud = BarrierAudit.__new__(BarrierAudit)
    aud.env, aud.ctrl, aud.negatives, aud.seed = _Stub(ctrl, 1.0), ctrl, [], 7
    ctrl.tick = 0.05  # [s] since the tick before
    rear = ctrl.barrier.case(LANE_REAR)
    truth = np.array([[0.0, 0.0, 8.0, 0.0], [-6.0, 0.0, 8.0, 0.0]])
    nb = Neighbour(1, LANE_REAR, rear, truth[1].copy(), fixed_speed=scale)
    sel = Selection(0.0, np.zeros(2), [nb])
    before = truth[1] - [8.0 * ctrl.tick, 0.0, 0.0, 0.0]  # where it was, seen exactly
    prev_sel = Selection(
        0.0, -np.array([8.0 * ctrl.tick, 0.0]), [Neighbour(1, LANE_REAR, rear, before)]
    )
    key = (1, LANE_REAR)
    prev = ({key: 0.5}, False, 0.0, {1: 8.0}, {key: prev_scale}, {key: (prev_sel, 0)})
    aud._prev = {0: prev}
    return aud, sel, [nb], truth[0], truth


def test_a_rear_vehicle_whose_scale_grew_is_rescaled_and_otherwise_unexplained():
    aud, sel, nbs, x, truth = _rear_case(prev_scale=8.0, scale=14.0)
    assert sel.worst_values(x, (0.0,) * 4)[0] < -aud.ctrl.cfg.cbf_tol  # negative at the truth
    aud._classify(0, sel, nbs, x, truth, None)
    assert [n.cls for n in aud.negatives] == ["rescaled"]
    aud, sel, nbs, x, truth = _rear_case(prev_scale=14.0, scale=14.0)  # negative control
    aud._classify(0, sel, nbs, x, truth, None)
    assert [n.cls for n in aud.negatives] == ["unexplained"]


def test_a_vehicle_that_left_its_tube_is_filed_as_such():
    aud, sel, nbs, x, truth = _rear_case(prev_scale=14.0, scale=14.0)
    psel, _ = aud._prev[0][5][(1, LANE_REAR)]
    psel.neighbours[0].z = psel.neighbours[0].z - [20.0, 0.0, 0.0, 0.0]  # seen 20 m farther back
    aud._classify(0, sel, nbs, x, truth, None)
    assert [n.cls for n in aud.negatives] == ["tube"]


@pytest.mark.slow
def test_a_held_lane_change_is_audited_on_the_neighbours_its_plan_kept():
    # free_lane changes lanes; under adv_ctrl some are found unsafe and held, and the plan
    # applied is the one solved again with the ego lane's neighbours (seed found by search:
    # the lane change's own first selection goes negative at the truth on its target lane)
    env = EnvSpec(load_config("highway"), "adv_ctrl", "robust_mpc")()
    aud, held = BarrierAudit(env), []
    audited_tick = env.controller.control

    def spy(scene):
        results = audited_tick(scene)
        for k, r in enumerate(results):
            if r.status == "lane_change_held":
                held.append({CASE_NAMES[nb.case] for nb in aud._used[k].neighbours})
        return results

    env.controller.control = spy
    aud.start(26)
    assert not run_episode(env, PolicySpec("scripted", "free_lane")(env), 26).collided
    assert len(held) > 10  # the episode holds lane changes
    assert not any({"lane_change_front", "lane_change_rear"} & cases for cases in held)
    assert aud.negatives == []  # the barriers it kept stay non-negative at the truth
