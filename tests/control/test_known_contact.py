"""A known safety failure of ``robust_mpc``, kept visible until it is mended (issue-4 note,
2026-12-16): at the intersection, noise-free, a CAV facing two red-light runners steers out of
its lane (0.46 rad off the lane heading, beyond the ``ego_heading_max`` its ellipse assumes) and
touches the CAV standing in the adjacent lane at 0.37 m/s. ``strict``: once the controller is
mended this test passes, pytest reports XPASS as a failure, and the marker must go."""

from __future__ import annotations

import numpy as np
import pytest

import safe_rmm
from safe_rmm.control.registry import make_controller


@pytest.mark.xfail(strict=True, raises=AssertionError,
                   reason="robust_mpc swerves out of lane at a crossing conflict")
def test_no_contact_when_a_cav_brakes_for_two_runners():
    plain = safe_rmm.make_env("intersection")
    env = safe_rmm.make_env("intersection", controller=make_controller("robust_mpc", plain.cfg))
    obs, _ = env.reset(seed=1837749766)
    rng = np.random.default_rng(5)  # random masked actions, as a random policy takes them
    while env.agents and env.world.time < 3.0:
        obs, *_ = env.step({a: int(rng.choice(np.flatnonzero(o["action_mask"])))
                            for a, o in obs.items()})
    assert not env.world.collisions, env.world.collisions
