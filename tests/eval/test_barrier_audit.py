"""The exact barrier statement (:mod:`safe_rmm.control.barrier`, "What is kept") on episodes
where the true barrier does go negative: every negative value of a barrier the robust
controller keeps, at the truth, falls into one of the documented exceptions
(:mod:`safe_rmm.eval.barrier_audit`), none is unexplained."""

import pytest

from safe_rmm.eval.barrier_audit import CLASSES, audit
from safe_rmm.eval.envspec import EnvSpec
from safe_rmm.eval.policies import PolicySpec
from safe_rmm.settings import load_config


@pytest.mark.slow
def test_every_negative_kept_barrier_is_a_documented_exception():
    # adv_ctrl intersection episodes (keep_lane_max) found by the audit with several classes,
    # the spawns inside the safe set, no collision
    env = EnvSpec(load_config("intersection"), "adv_ctrl", "robust_mpc")()
    negatives, collided = audit(env, PolicySpec("scripted", "keep_lane_max")(env), [574372308])
    assert collided == 0
    found = {n.cls for n in negatives}
    assert {"fallback", "new", "recovery"} <= found  # the audit sees them
    assert found <= set(CLASSES) - {"unexplained"}, [n for n in negatives if n.cls == "unexplained"]
    assert min(n.value for n in negatives if n.cls == "tolerance") >= -env.controller.cfg.cbf_tol
