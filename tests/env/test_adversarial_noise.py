"""The adversarial perception model ``adv_ctrl``: the box vertex that relaxes the robust
controller's constraints most, and that the robust controller still survives."""

from __future__ import annotations

import numpy as np
import pytest

import safe_rmm
from safe_rmm.env.noise import NoiseConfig, make_noise
from safe_rmm.robustness import PERCEPTION_BOUND


class _World:
    def __init__(self, state):
        self.state = state


def _adv(state, observers, cfg=None):
    model = make_noise("adv_ctrl", cfg or NoiseConfig())
    model.reset(np.random.default_rng(0), np.asarray(observers), len(state))
    model.bind(_World(state))
    return model


def test_error_is_the_box_vertex_farthest_from_each_observer():
    rng = np.random.default_rng(1)
    state = np.zeros((6, 6))
    state[:, :2] = rng.uniform(-30, 30, (6, 2))
    observers = [4, 0, 2]
    err = _adv(state, observers).error(0.0)
    assert err.shape == (3, 6, 4)
    b = NoiseConfig().adv_bound
    assert b == PERCEPTION_BOUND == NoiseConfig().bound("adv_ctrl")
    for k, i in enumerate(observers):
        assert np.all(err[k, i] == 0.0)  # the ego is exact
        for j in range(6):
            if j == i:
                continue
            assert np.all(np.abs(err[k, j]) == b)
            true = np.linalg.norm(state[j, :2] - state[i, :2])
            seen = np.linalg.norm(state[j, :2] + err[k, j, :2] - state[i, :2])
            others = state[j, :2] + rng.uniform(-b, b, (500, 2)) - state[i, :2]
            assert seen > true and seen >= np.linalg.norm(others, axis=1).max()
            # it seems to move away from the observer
            assert np.dot(err[k, j, 2:], state[j, :2] - state[i, :2]) > 0


def test_adv_bound_is_configurable_and_validated():
    err = _adv(
        np.array([[0.0, 0, 0, 0, 0, 0], [10, -5, 0, 0, 0, 0]]), [0], NoiseConfig(adv_bound=2.0)
    ).error(0.0)
    assert np.allclose(err[0, 1], [2.0, -2.0, 2.0, -2.0])
    with pytest.raises(ValueError):
        NoiseConfig(adv_bound=-1.0)


def test_adv_ctrl_in_the_environment_follows_the_truth():
    env = safe_rmm.make_env("highway", noise="adv_ctrl", seed=0)
    obs, infos = env.reset(seed=0)
    for _ in range(3):
        obs, _, _, _, infos = env.step({a: 0 for a in env.agents})
    err = next(iter(infos.values()))["perception_error"]
    assert np.allclose(np.abs(err), PERCEPTION_BOUND)


def _episode(scenario: str, seed: int, sets: tuple[str, ...] = ()):
    """The :class:`~safe_rmm.eval.episode.EpisodeRecord` of episode ``seed`` of ``scenario``
    (with the ``sets`` overrides): keep_lane_max over the robust MPC under adv_ctrl."""
    from safe_rmm.eval.envspec import EnvSpec
    from safe_rmm.eval.episode import run_episode
    from safe_rmm.eval.policies import PolicySpec
    from safe_rmm.settings import load_config

    env = EnvSpec(load_config(scenario, None, sets), "adv_ctrl", "robust_mpc")()
    return run_episode(env, PolicySpec("scripted", "keep_lane_max")(env), seed)


@pytest.mark.slow
def test_robust_mpc_survives_adv_ctrl_on_the_found_episode():
    """Issue 18's adversary found it: CAV 2 hit runner 3 at 4.9 s (11.7 m/s) from a spawn
    inside the safe set. It had committed at speed to the runner's conflict, was held up just
    short of its zone by another crossing HDV, and hurried off from walking pace blind to the
    runner; a committed CAV now keeps the constraint of a vehicle it cannot clear the zone ahead
    of (tests/control/test_commitment.py has the mechanism and its negative control)."""
    rec = _episode("intersection", 742431198)
    assert not rec.collided, rec.collisions


@pytest.mark.slow
@pytest.mark.parametrize("seed", [889305683, 3740186106])
def test_robust_mpc_survives_adv_ctrl_with_an_oncoming_priority_cav(seed):
    """Issue 18's adv_ctrl sweep (intersection, keep_lane_max, seed 18) found these: a CAV
    turning left yields to the priority CAV coming straight from the opposite arm and stands
    short of the zone; the velocity error made the oncoming CAV look possibly along, a case-i
    vehicle whose approach ``no_reverse`` hid, and the yielder crept into its path. no_reverse
    now holds only for vehicles whose reported lanes run the ego's way
    (tests/control/test_oncoming.py has the mechanism and its negative control)."""
    rec = _episode("intersection", seed)
    assert not rec.collided, rec.collisions


@pytest.mark.slow
def test_robust_mpc_keeps_the_cav_order_through_a_crossing_under_adv_ctrl():
    """A CAV-CAV crossing where the order must not flip mid-crossing (intersection, adv_ctrl,
    keep_lane_max, episode seed 3863515468): CAV 1 (N0-left, slow) commits at 3.0 s and CAV 0
    (S0-straight, fast) at 3.15 s. A rule that ranks the commit bit first and breaks the
    both-committed tie by index moved CAV 1 from first to second at 3.15 s; it fell back
    inside the zone and CAV 0 hit it at 4.65 s."""
    rec = _episode("intersection", 3863515468)
    assert not rec.collided, rec.collisions


@pytest.mark.slow
def test_robust_mpc_survives_adv_ctrl_when_held_up_before_a_committed_crossing():
    """Found by reproduce's adv_ctrl column (docs/reference's evaluation episodes, seed 0):
    every robust method and RULE collide on episode 1355359843 from a spawn inside the safe set
    (barrier 0.34). CAV 1 (lane 2, northbound) commits at speed to cross ahead of runner 4
    (``cross_ahead_ok`` true: worst end of the box, fastest perceived speed) while it keeps
    the constraint of crossing HDV 3, which slows it (8.6 -> 6.2 m/s by 1.6 s); then it can
    no longer clear ahead of 4, whose constraint returns, the QP is infeasible from 1.8 s,
    and the fallback stops it at y = -7.67 m with its nose in 4's path; 4 hits it at 3.39 s.
    The two zones (s = 86.75 and 97.25 m on CAV 1's lane) do not overlap, but CAV 1 could not
    stop between them after clearing the first: with ``barrier.cross_chain_stop`` they are one
    block, and CAV 1 stops before it while it still can (negative control: without it, the
    collision)."""
    for stop, collides in ((True, False), (False, True)):
        rec = _episode("intersection", 1355359843, (f"barrier.cross_chain_stop={stop}",))
        assert rec.collided == collides, (stop, rec.collisions)


@pytest.mark.slow
def test_robust_mpc_survives_adv_ctrl_behind_a_cav_standing_past_a_diverge():
    """Found by the adv_ctrl sweep of keep_lane_max at the intersection (seed 0): in episode
    4177020438 CAV 1 (straight on, lane 0) stands at s = 89 m, just past the split from the
    left turn (lane 1), 2.63 m off the left turn's centre line; CAV 2 turning left behind it
    saw it, under the adversary's (+5.5, +5.5) m error, in the case (i) band at some ticks and
    not at others (the box's far edge 2.653 m from the line, the band 2.65 m), accelerated from
    rest and hit it at 11.85 s. With ``barrier.diverge_follow`` (control.diverges) CAV 2 follows
    CAV 1 until its lane is MERGE_APART from the left turn's (negative control: without it,
    the collision). ``barrier.box_corners`` (the box reaching the truth) mends it too, so it
    is off here; so is ``barrier.clear_bits``, which ends the standstill of CAV 1 that sets
    the scene up (tests/control/test_clear_bits.py)."""
    for follow, corners, collides in ((True, False, False), (False, False, True)):
        sets = (f"barrier.diverge_follow={follow}", f"barrier.box_corners={corners}")
        sets += ("barrier.clear_bits=false",)
        rec = _episode("intersection", 4177020438, sets)
        assert rec.collided == collides, (follow, corners, rec.collisions)


@pytest.mark.slow
def test_robust_mpc_survives_adv_ctrl_beside_a_cav_standing_in_a_turn():
    """Found by an adv_ctrl sweep of keep_lane_max on intersection_dense (--seed 2000): in
    episode 1362199694 CAV 2 stands on its left turn (lane 1) at s = 87.58 m, its body in the
    zone of lane 12, and CAV 3 on lane 12 (lower priority, committed at 0.5 m/s) dropped it
    and hit it at 10.98 s. Two holes: the box perceived at the truth's (+5.5, -5.5) m vertex,
    projected linearly on the curved turn, ended 22 cm short of the truth (87.36 m against
    87.58 m), just before the zone (87.42 m); and a standing vehicle's box that does reach
    into the zone counted as one the ego can clear ahead of (it never arrives). Mended by
    ``barrier.box_corners`` with the rule that a box in the zone is never cleared ahead of
    (95b795b: without the corners it collided, then). The later mends (the lane-report
    bands, 7c9d429; ``cross_chain_hurry``) avoid it without the corners too, so the negative
    controls are the unit tests of the two holes (test_select_kernels' corners on the left
    turn, test_commitment's standing box in the zone)."""
    rec = _episode("intersection_dense", 1362199694)
    assert not rec.collided, rec.collisions


@pytest.mark.slow
def test_robust_mpc_survives_adv_ctrl_when_clearing_a_runner_leaves_no_room_to_stop():
    """Found by a 1000-episode adv_ctrl sweep of keep_lane_max at the intersection (--seed
    5000): in episode 440989637 CAV 0 (lane 2, northbound, 4.3 m/s) keeps the crossing
    constraint of runner 4 (lane 14, 9.65 m/s) without a stop, since it could clear that zone
    ahead of it, while a stop before the zone of HDV 3 farther on holds its speed; it never
    hurries, runner 4's zone comes too close to stop before, the QP is infeasible from 4.0 s,
    and the fallback stops it with its nose in 4's path (5.12 s). The two zones were apart by
    more than its stopping distance at 4.3 m/s, but not at the speed clearing the first zone
    ahead of the runner takes: with ``barrier.cross_chain_stop`` the room between zones is the
    stopping distance at the speed the ego leaves a zone with when it hurries through it
    (crossings._room, ``barrier.cross_chain_hurry``), so they are one block and it stops
    before it while it still can (negative control: the room at its speed now, the
    collision; ``barrier.clear_follow`` and ``barrier.commit_spare``, which keep it safe on
    their own, off there too)."""
    for hurry, collides in ((True, False), (False, True)):
        sets = (f"barrier.cross_chain_hurry={hurry}", f"barrier.clear_follow={hurry}")
        sets += () if hurry else ("barrier.commit_spare=0",)
        rec = _episode("intersection", 440989637, sets)
        assert rec.collided == collides, (hurry, rec.collisions)


@pytest.mark.slow
def test_robust_mpc_survives_adv_ctrl_when_a_yielding_cav_stands_past_a_merge_wait_point():
    """Found by a 1000-episode adv_ctrl sweep of keep_lane_max on intersection_dense (--seed
    6000, main 3406c99): in episode 2849528649 CAV 4 (lane 10, southbound) yields to CAV 0 at
    the merge of CAV 0's right turn (lane 15) into its lane, creeps past its wait point (94.5 m)
    while CAV 0 waits behind another CAV, and when CAV 0 moves off its QP is infeasible and the
    fallback stops it at 96.58 m: short of ``s_e - zone_clear`` (97.85 m), so not committed,
    but with its body in lane 15's path. CAV 0, going first by the index rule, ignores it and
    drives into it (13.22 s). With ``barrier.merge_commit`` a vehicle past a merge's wait point
    is committed to the merge (it reports so over V2V), so CAV 0 yields to it (negative
    control: without, the collision)."""
    for commit, collides in ((True, False), (False, True)):
        rec = _episode("intersection_dense", 2849528649, (f"barrier.merge_commit={commit}",))
        assert rec.collided == collides, (commit, rec.collisions)


@pytest.mark.slow
def test_robust_mpc_survives_adv_ctrl_when_the_vehicle_ahead_could_stop_it_in_a_zone():
    """Found by the same sweep (intersection_dense, adv_ctrl, --seed 6000): in episode
    3944714542 CAV 0 (lane 5) follows CAV 1 through the box and is committed to crossing ahead
    of HDV 6 (lane 2, 9.9 m/s, it keeps its speed), so it drops HDV 6's constraint; CAV 1
    slows in front of it, at 3.75 s CAV 0 can no longer clear the zone ahead of HDV 6, its QP
    is infeasible from 3.8 s and the fallback stops it in HDV 6's path (5.44 s). With
    ``barrier.clear_exit`` a zone the vehicle ahead may stop the ego in is not cleared ahead of,
    so it stops before the zone ("don't block the box"; negative control: without, the
    collision)."""
    for clear, collides in ((True, False), (False, True)):  # clear_follow, commit_spare too
        sets = (f"barrier.clear_exit={clear}", f"barrier.clear_follow={clear}")
        sets += () if clear else ("barrier.commit_spare=0",)
        rec = _episode("intersection_dense", 3944714542, sets)
        assert rec.collided == collides, (clear, rec.collisions)


@pytest.mark.slow
def test_robust_mpc_survives_adv_ctrl_when_the_vehicle_ahead_holds_it_up():
    """Found by the barrier audit's sweep (intersection, adv_ctrl, episode seed 2): CAV 1 on
    its left turn is committed to cross ahead of runner 4 (10.25 m/s) and drops its constraint
    to hurry, but the ellipse of HDV 3 ahead of it holds it at 5.3 m/s; from 3.15 s it can no
    longer clear the zone ahead of the runner, its QP is infeasible and the fallback stops it
    in the runner's path (4.8 s, 10.2 m/s). With ``barrier.clear_follow`` a zone the ego cannot
    hurry out of behind the vehicles ahead is not cleared ahead of, so it yields in time
    (negative control: without, the collision; ``barrier.commit_spare``, which keeps it safe
    on its own, off there too)."""
    for follow, collides in ((True, False), (False, True)):
        sets = (f"barrier.clear_follow={follow}",) + (() if follow else ("barrier.commit_spare=0",))
        rec = _episode("intersection", 2, sets)
        assert rec.collided == collides, (follow, rec.collisions)


@pytest.mark.slow
def test_robust_mpc_survives_adv_ctrl_when_a_go_had_no_time_to_spare():
    """intersection, adv_ctrl, episode seed 15 (the same sweep): CAV 1 (lane 8, 8.3 m/s) went
    on towards the block of the zones of runner 3 (lane 6, 9.6 m/s) and HDV 4 (9.65 m/s)
    since it could clear both ahead of them, HDV 4's with 0.024 s to spare; it committed one
    tick later with 0.001 s, and its hurry from cruising lagged the model (actuator lag), so at
    the next tick it could no longer clear HDV 4's zone ahead: HDV 4's constraint came back
    inside the block, its ellipse slowed CAV 1 from 8.7 to 7.4 m/s, runner 3's constraint came
    back with its worst case negative, the QP was infeasible and the fallback stopped CAV 1 in
    the runner's path (3.09 s, 9.8 m/s). With ``barrier.commit_spare`` an ego that can still
    stop goes on only with time to spare, so CAV 1 stops before the block (negative control:
    with no spare, the collision)."""
    for sets, collides in (((), False), (("barrier.commit_spare=0",), True)):
        rec = _episode("intersection", 15, sets)
        assert rec.collided == collides, (sets, rec.collisions)
