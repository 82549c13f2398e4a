"""RULE's safe sequencing at a conflict point by hand: reach times, slacks, first or second,
worst case versus nominal (:mod:`safe_rmm.baselines.sequencing`)."""

from __future__ import annotations

import numpy as np
import pytest

from safe_rmm.baselines.rule_config import RuleConfig
from safe_rmm.baselines.sequencing import Conflict, choose, ego_profiles, reach_time, slacks

CLEAR = 0.5 * (4.5 + 1.8) + 1.0  # default body (length + width) / 2 + clearance = 4.15 m
A_MAX, A_MIN = 3.924, -5.886
LEVELS = [A_MAX, 0.8 * A_MAX, 0.6 * A_MAX, 0.4 * A_MAX, 0.2 * A_MAX, 0.0]  # KLM, KL_4 .. KL_0


def profiles(s0=0.0, v0=10.0, a_refs=LEVELS, cap=15.0):
    return ego_profiles(
        s0, v0, a_refs, np.array([0.0, 1e4]), np.array([cap, cap]), 1.5, A_MIN, A_MAX, 10.0, 0.1
    )


def test_reach_time_closed_forms():
    assert reach_time(20.0, 10.0, 0.0, 15.0) == pytest.approx(2.0)
    assert reach_time(-1.0, 0.0, 0.0, 15.0) == 0.0
    assert reach_time(5.0, 0.0, 0.0, 15.0) == np.inf
    assert reach_time(16.0, 0.0, 2.0, 100.0) == pytest.approx(4.0)  # 16 = 2 t^2 / 2
    assert reach_time(8.0, 0.0, 4.0, 4.0) == pytest.approx(1.0 + 6.0 / 4.0)  # 2 m ramp + cruise


def test_slacks_by_hand_at_constant_speed():
    """Ego holds 10 m/s 30 m before the point: it clears it at (30 + 4.15) / 10 = 3.415 s."""
    t, s, v = profiles(a_refs=[0.0])
    cfg = RuleConfig()
    hdv = Conflict(30.0, dist=100.0, speed=10.0, eps_s=5.5, eps_v=5.5)
    first, second = slacks(t, s, v, hdv, cfg, CLEAR)
    # earliest HDV: 94.5 m away at 15.5 m/s; it enters the headway 4.15 + 1.2*15.5 + 6.74 m
    head = CLEAR + 1.2 * 15.5 + 6.74
    assert first[0] == pytest.approx((94.5 - head) / 15.5 - 3.415, abs=1e-6)
    assert first[0] > 0  # the ego goes first
    # latest HDV: 105.5 m away at 4.5 m/s clears after (105.5 + 4.15) / 4.5 s; the ego reaches
    # its own headway line (s + 1.2 * 10 = 30 - 4.15 - 6.74) at 0.711 s: far too early
    assert second[0] == pytest.approx((30 - CLEAR - 6.74 - 12.0) / 10 - 109.65 / 4.5, abs=1e-6)


def test_ego_goes_first_when_far_ahead():
    t, s, v = profiles(s0=0.0, v0=10.0)
    far = Conflict(30.0, dist=100.0, speed=10.0, eps_s=5.5, eps_v=5.5)
    assert choose(t, s, v, [far], RuleConfig(), CLEAR, committed=False) == 0  # KEEP_LANE_MAX


def test_ego_yields_when_worst_case_hdv_arrives_within_headway():
    """HDV 20 m before the point: its earliest version is already inside its headway, so the
    ego cannot go first; 80 m before the point, the ego can arrive after its latest version
    (24.5 m + 4.15 m at 4.5 m/s: 6.37 s) has cleared, holding or gently accelerating."""
    t, s, v = profiles(s0=0.0, v0=5.0)
    near = Conflict(80.0, dist=20.0, speed=10.0, eps_s=4.5, eps_v=5.5)
    first, second = slacks(t, s, v, near, RuleConfig(), CLEAR)
    assert (first < 0).all()
    assert second[0] < 0 and second[-1] > 0  # KLM arrives too early, KL_0 after it cleared
    row = choose(t, s, v, [near], RuleConfig(), CLEAR, committed=False)
    assert row > 0 and second[row] >= 0 and (second[:row] < 0).all()  # fastest safe yield
    # nothing works when the point is close: hold (KL_0), or hurry if it can no longer stop
    t, s, v = profiles(s0=60.0, v0=10.0)
    assert choose(t, s, v, [near], RuleConfig(nominal_fallback=False), CLEAR, False) == 5
    assert choose(t, s, v, [near], RuleConfig(nominal_fallback=False), CLEAR, True) == 0


def test_worst_case_is_more_conservative_than_nominal():
    t, s, v = profiles(s0=0.0, v0=10.0)
    c = Conflict(30.0, dist=60.0, speed=10.0, eps_s=5.5, eps_v=5.5)
    robust = RuleConfig(nominal_fallback=False)
    nominal = RuleConfig(epsilon=0.0, epsilon_speed=0.0, nominal_fallback=False)
    c0 = Conflict(30.0, dist=60.0, speed=10.0)
    assert choose(t, s, v, [c0], nominal, CLEAR, False) == 0  # nominally it goes first
    assert choose(t, s, v, [c], robust, CLEAR, False) > 0  # not against the worst case
    rng = np.random.default_rng(0)
    strict = RuleConfig(nominal_fallback=False)
    for _ in range(300):  # the worst-case choice is never faster than the nominal one
        t, s, v = profiles(s0=0.0, v0=rng.uniform(0, 15))
        cs = [
            Conflict(
                rng.uniform(10, 80),
                rng.uniform(-5, 120),
                rng.uniform(0, 15),
                rng.choice([0.0, A_MAX]),
                15.0,
                bool(rng.random() < 0.8),
            )
            for _ in range(rng.integers(1, 4))
        ]
        worst = [Conflict(**{**c.__dict__, "eps_s": 5.5, "eps_v": 5.5}) for c in cs]
        assert choose(t, s, v, worst, strict, CLEAR, False) >= choose(
            t, s, v, cs, strict, CLEAR, False
        )
