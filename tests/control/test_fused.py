"""The fused closed loop bound to an episode (control.fused): which worlds can fuse, and a loop
runs only the objects it was built for."""

from __future__ import annotations

import safe_rmm
from safe_rmm.control.base import FastLaw
from safe_rmm.control.fused import FusedLoop, can_fuse


def test_only_plain_drivers_without_mobil_can_fuse():
    plain = safe_rmm.make_env("highway", seed=1)
    plain.reset()
    mobil = safe_rmm.make_env("highway", seed=1, drivers={"mobil": True})
    mobil.reset()
    assert can_fuse(plain.world)
    assert not can_fuse(mobil.world)


def test_a_loop_is_bound_to_its_world_planner_and_law():
    env = safe_rmm.make_env("highway", seed=1)
    env.reset()
    law = env.controller.fast_law()
    assert law is not None
    loop = FusedLoop(env.world, env.planner, law)
    assert loop.bound_to(env.world, env.planner, law)
    assert not loop.bound_to(env.world, env.planner, FastLaw(law.code, law.params))
    env.reset()  # a new episode builds a new world
    assert not loop.bound_to(env.world, env.planner, law)
