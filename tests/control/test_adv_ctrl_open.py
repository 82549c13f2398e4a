"""Open collisions of the robust MPC under ``adv_ctrl``, as strict xfails: a fix turns them into
passes (and must then drop the mark).

Found by a 200-episode sweep on main 2aeaeb2 (intersection, robust_mpc, keep_lane_max,
adv_ctrl, seed 1000), all from spawns inside the safe set. One cause, with variants in what
holds the ego back: *a hurry held up by a chained conflict*. A CAV committed to crossing ahead
of a red-light runner A drops A's constraint (:func:`~safe_rmm.control.crossings.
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

HELD = "hurry held up by a chained conflict: committed ahead of runner A, the ego keeps "

CASES = [
    pytest.param(
        3404206496,
        (1, 4),
        marks=pytest.mark.xfail(
            strict=True,
            reason=HELD + "runner B's crossing ellipse: CAV 1 S0-straight hurries ahead of "
            "HDV 4 (W1-straight, zone s 82.6-90.9) while the ellipse of HDV 3 (E0-straight, "
            "zone from 89.6) brakes it; fallback from 2.1 s, stands at s 88.0 in HDV 4's zone",
        ),
        id="3404206496-B-ellipse",
    ),
    pytest.param(
        1022043881,
        (0, 3),
        marks=pytest.mark.xfail(
            strict=True,
            reason=HELD + "runner B's cross_yield stops and case-i wall: CAV 0 N1-straight "
            "hurries ahead of HDV 3 (E1-straight, zone 82.6-90.9) while HDV 4 (box on W0 "
            "lanes, zone edges 86.1-89.6) holds it at 3 m/s; fallback 3.45 s, stands at 84.3",
        ),
        id="1022043881-B-stop-wall",
    ),
    pytest.param(
        1937528798,
        (0, 3),
        marks=pytest.mark.xfail(
            strict=True,
            reason=HELD + "a merge wait for A's other lane hypothesis: CAV 0 N0-straight "
            "hurries ahead of HDV 3 as E0-straight (zone 86.1-94.4) and waits for it as "
            "E0-left (merge); fallback 3.1 s, stands at 87.9 in the crossing zone",
        ),
        id="1937528798-merge-wait",
    ),
    pytest.param(
        2631050512,
        (2, 4),
        marks=pytest.mark.xfail(
            strict=True,
            reason=HELD + "runner B's cross_yield stop: CAV 2 S1-straight hurries ahead of "
            "HDV 4 (W0-straight, zone 86.1-94.4) and stops for HDV 3 (E1-straight) at its "
            "zone edge 93.1; fallback 2.4 s, stands at 89.5 in HDV 4's zone",
        ),
        id="2631050512-B-stop",
    ),
    pytest.param(
        2682397824,
        (2, 3),
        marks=pytest.mark.xfail(
            strict=True,
            reason=HELD + "runner B's ellipse, then its cross_yield stop: CAV 2 N0-straight "
            "hurries ahead of HDV 3 (E0-straight, zone 86.1-94.4) while HDV 4 (W1-straight, "
            "edge 93.1) brakes it; fallback 2.55 s, stands at 90.1 in HDV 3's zone",
        ),
        id="2682397824-B-ellipse-stop",
    ),
]


@pytest.mark.slow
@pytest.mark.parametrize("seed, pair", CASES)
def test_robust_mpc_clears_or_yields_a_chained_crossing(seed, pair):
    """From spawns inside the safe set (intersection, robust_mpc, keep_lane_max, adv_ctrl), no
    collision. On main 2aeaeb2 CAV ``pair[0]`` and runner ``pair[1]`` collide (the reason)."""
    from safe_rmm.eval.envspec import EnvSpec
    from safe_rmm.eval.episode import run_episode
    from safe_rmm.eval.policies import PolicySpec
    from safe_rmm.settings import load_config

    env = EnvSpec(load_config("intersection"), "adv_ctrl", "robust_mpc")()
    rec = run_episode(env, PolicySpec("scripted", "keep_lane_max")(env), seed)
    assert not rec.collided, (pair, rec.collisions)


DENSE = [
    pytest.param(
        seed,
        marks=pytest.mark.xfail(
            strict=True,
            reason=HELD + "a cross_yield stop for A's other lane hypothesis (and the CAV "
            "order's ellipses): CAV 4 E1-straight hurries ahead of HDV 6 as S1-straight "
            "(zone 82.6-90.9) and stops for it as S0-straight (its box spans both lanes) at "
            "86.1; fallback, stands in the S1 zone",
        ),
        id=str(seed),
    )
    for seed in (672137812, 3790172777)
]


@pytest.mark.slow
@pytest.mark.parametrize("seed", DENSE)
def test_robust_mpc_dense_coordinated_clears_or_yields(seed):
    """intersection_dense, coordinated action set, first_come, adv_ctrl (sweep seed 16): no
    collision. On main 2aeaeb2 CAV 4 and runner HDV 6 collide (the reason)."""
    from safe_rmm.eval.envspec import EnvSpec
    from safe_rmm.eval.episode import run_episode
    from safe_rmm.eval.policies import PolicySpec
    from safe_rmm.settings import load_config

    cfg = load_config("intersection_dense", sets=["planner.action_set=coordinated"])
    env = EnvSpec(cfg, "adv_ctrl", "robust_mpc")()
    rec = run_episode(env, PolicySpec("scripted", "first_come")(env), seed)
    assert not rec.collided, rec.collisions
