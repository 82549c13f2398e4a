"""Collisions of the robust MPC under ``adv_ctrl`` from chained crossings, mended by
``barrier.cross_chain`` (:func:`~safe_rmm.control.crossings.chain_blocks`); negative controls:
without it, each collides as on main 2aeaeb2.

Found by a 200-episode sweep on main 2aeaeb2 (intersection, robust_mpc, keep_lane_max,
adv_ctrl, seed 1000), all from spawns inside the safe set. One cause, with variants in what
holds the ego back: *a hurry held up by a chained conflict*. A CAV committed to crossing ahead
of a red-light runner A drops A's constraint (:func:`~safe_rmm.control.commitment.
cross_ahead_ok`: it assumes the ego accelerates through A's zone) while it keeps another
obligation whose stop point lies before the exit of A's zone (``s_e + clr``): runner B's
crossing ellipse or ``cross_yield`` stop where B's zone begins before A's ends (the near and
far lanes of a straight crossing overlap), a merge wait for the same runner's other lane
hypothesis, or a case-(i) wall of a runner crossing in its path. The ego brakes short of A's
exit, ``cross_ahead_ok`` for A turns false once it can neither stop before A's zone nor clear
it, the constraint returns (infeasible), the fallback brakes it to a standstill inside A's zone
and A hits it. The two intersection_dense seeds (coordinated, first_come) are the same, held by
a ``cross_yield`` stop for the same runner on the adjacent parallel lane (its error box spans
both) and by the CAV order's ellipses. Pre-commitment, neither decision saw the other: A's
yield stop is set only when A alone cannot be cleared, and B's ellipse is kept (the ego is not
committed to B) although it makes the ego too slow to clear A.
"""

import pytest

CASES = [
    # (seed, colliding pair on main 2aeaeb2 / with barrier.cross_chain=false, what held it)
    (3404206496, (1, 4)),  # CAV 1 S0-straight / HDV 4 W1-straight; HDV 3's ellipse
    (1022043881, (0, 3)),  # CAV 0 N1-straight / HDV 3 E1-straight; HDV 4's stops and wall
    (1937528798, (0, 3)),  # CAV 0 N0-straight / HDV 3 E0-straight; its E0-left merge wait
    (2631050512, (2, 4)),  # CAV 2 S1-straight / HDV 4 W0-straight; HDV 3's cross_yield stop
    (2682397824, (2, 3)),  # CAV 2 N0-straight / HDV 3 E0-straight; HDV 4's ellipse, stop
]


@pytest.mark.slow
@pytest.mark.parametrize("seed, pair", CASES)
@pytest.mark.parametrize("chain", [True, False])
def test_robust_mpc_clears_or_yields_a_chained_crossing(seed, pair, chain):
    """From spawns inside the safe set (intersection, robust_mpc, keep_lane_max, adv_ctrl), no
    collision with ``barrier.cross_chain`` (overlapping zones are one decision,
    :func:`~safe_rmm.control.crossings.chain_blocks`). Negative control: without it, CAV
    ``pair[0]`` and runner ``pair[1]`` collide as on main 2aeaeb2 (with no time to spare asked
    of a go, ``barrier.commit_spare``, which keeps 2631050512 safe on its own)."""
    from safe_rmm.eval.envspec import EnvSpec
    from safe_rmm.eval.episode import run_episode
    from safe_rmm.eval.policies import PolicySpec
    from safe_rmm.settings import load_config

    sets = [f"barrier.cross_chain={str(chain).lower()}"]
    cfg = load_config("intersection", sets=sets + ([] if chain else ["barrier.commit_spare=0"]))
    env = EnvSpec(cfg, "adv_ctrl", "robust_mpc")()
    rec = run_episode(env, PolicySpec("scripted", "keep_lane_max")(env), seed)
    if chain:
        assert not rec.collided, (pair, rec.collisions)
    else:
        assert [tuple(c[:2]) for c in rec.collisions] == [pair]


@pytest.mark.slow
@pytest.mark.parametrize("seed", [672137812, 3790172777])
@pytest.mark.parametrize("chain", [True, False])
def test_robust_mpc_dense_coordinated_clears_or_yields(seed, chain):
    """intersection_dense, coordinated action set, first_come, adv_ctrl (sweep seed 16): CAV 4
    (E1-straight), committed ahead of runner HDV 6 (its box on S1- and S0-straight), was held
    by the CAVs it yields to (the CAV order); with ``barrier.cross_chain`` their zones are part
    of the block, so it stops before it. Negative control: without it, CAV 4 and HDV 6
    collide as on main 2aeaeb2 (and, since ``barrier.clear_exit`` and ``barrier.clear_follow``,
    which keep 3790172777 safe on their own, without those too)."""
    from safe_rmm.eval.envspec import EnvSpec
    from safe_rmm.eval.episode import run_episode
    from safe_rmm.eval.policies import PolicySpec
    from safe_rmm.settings import load_config

    sets = ["planner.action_set=coordinated", f"barrier.cross_chain={str(chain).lower()}"]
    if not chain:
        sets += ["barrier.clear_exit=false", "barrier.clear_follow=false"]
    env = EnvSpec(load_config("intersection_dense", sets=sets), "adv_ctrl", "robust_mpc")()
    rec = run_episode(env, PolicySpec("scripted", "first_come")(env), seed)
    if chain:
        assert not rec.collided, rec.collisions
    else:
        assert [tuple(c[:2]) for c in rec.collisions] == [(4, 6)]
