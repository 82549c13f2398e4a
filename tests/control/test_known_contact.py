"""A safety failure of ``robust_mpc`` found in training (issue-4 note, 2026-12-16), kept as a
regression test: at the intersection, noise-free, a CAV facing two red-light runners steered out
of its lane (0.46 rad off the lane heading, beyond the ``ego_heading_max`` its ellipses assume)
and touched the CAV standing in the adjacent lane at 0.37 m/s. The plan's heading bound
(``MpcConfig.heading_bound``, :mod:`tests.control.test_heading_bound`) mended it; without the
bound the contact comes back (with OSQP, the solver it was found with: DAQP's exact plans
do not touch on this seed even without the bound; its own negative control is in
:mod:`tests.control.test_heading_bound`)."""

from __future__ import annotations

import numpy as np
import pytest

import safe_rmm
from safe_rmm.control.registry import make_controller


def _contacts(**mpc) -> list:
    plain = safe_rmm.make_env("intersection", mpc=mpc)
    env = safe_rmm.make_env(
        "intersection", controller=make_controller("robust_mpc", plain.cfg), mpc=mpc
    )
    obs, _ = env.reset(seed=1837749766)
    rng = np.random.default_rng(5)  # random masked actions, as a random policy takes them
    while env.agents and env.world.time < 3.0:
        obs, *_ = env.step(
            {a: int(rng.choice(np.flatnonzero(o["action_mask"]))) for a, o in obs.items()}
        )
    return env.world.collisions


@pytest.mark.parametrize("solver", ["osqp", "daqp"])
def test_no_contact_when_a_cav_brakes_for_two_runners(solver):
    assert not _contacts(solver=solver)


def test_the_contact_comes_back_without_the_heading_bound():
    assert _contacts(heading_bound=False, solver="osqp")
