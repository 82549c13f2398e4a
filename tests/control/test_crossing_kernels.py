"""The case (iii) kernels are bit-identical to the Python forms they replaced.

:func:`~safe_rmm.control.crossing_kernels.crossing_candidates` against the numpy candidate scan
below (the form of ``crossings._candidates`` before the kernel: :func:`~safe_rmm.control.
crossings.project` per conflicting lane, numpy masks, :func:`~safe_rmm.control.commitment.
cross_ahead_ok` per candidate, with no time to spare and with ``commit_spare``), on random
scenes of the intersection: vehicles near and on its lanes, standing or reversing, some placed
by lane reports, the ego anywhere on a lane with conflicts. Equality is exact (the same
candidates in the same order, the same floats).
"""

from __future__ import annotations

import numpy as np
from conftest import intersection_road

from safe_rmm.control.barrier_config import BarrierConfig
from safe_rmm.control.commitment import clear_time, cross_ahead_ok
from safe_rmm.control.crossing_kernels import clear_time_nb, max_curvature
from safe_rmm.control.crossings import _candidates, project
from safe_rmm.control.road_conflicts import lane_conflicts
from safe_rmm.control.selection_inputs import Approach, EgoView, Marks, Seen, SelectContext
from safe_rmm.sim.dynamics import VehicleConfig

ROAD, _ = intersection_road()
LANES = [ln.id for ln in ROAD.lanes if lane_conflicts(ROAD, ln.id)]


def _candidates_numpy(ego, seen, ctx, marks):
    """The numpy form of ``crossings._candidates`` (its reference)."""
    road, cfg, lane, s_i = ctx.road, ctx.barrier, ego.lane, ego.s
    others, reports, (case, used) = seen.others, seen.reports, marks
    conflicts, clr, spare = lane_conflicts(road, lane), cfg.zone_clear, cfg.commit_spare
    free = (case < 0) & (np.arange(len(others)) != ego.index)
    cands = []
    for other in sorted({c[0] for c in conflicts}):
        s, d, es, ed, vt, ev = project(road, other, others, cfg.epsilon)
        on = np.abs(d) - ed < 0.5 * road.lanes[other].width
        if used is not None and reports is not None:
            on = np.where(used, reports[:, other] > 0.0, on)
        on &= free & (vt + ev >= 0.0)
        for c in conflicts:
            o, s_e, s_o, _wait = c
            if o != other or s_i > s_e + clr or s_e - s_i > cfg.cross_range:
                continue
            live = on & (s - es <= s_o + clr) & (s_o - s < cfg.cross_range)
            for j in np.nonzero(live)[0].tolist():
                a = Approach(float(s[j] + es[j]), float(vt[j] + ev[j]))
                ok, sure = (bool(cross_ahead_ok(ego, ctx, c, a, t)) for t in (0.0, spare))
                cands.append((j, c, a, ok, sure))
    return cands, free


def _scene(rng, n: int):
    """(n, 4) perceived states: most near a random lane's centre, moving along it or not."""
    z = np.empty((n, 4))
    for j in range(n):
        ln = ROAD.lanes[int(rng.integers(len(ROAD.lanes)))]
        s = rng.uniform(-5.0, ln.length + 5.0)
        h = float(ln.heading(s))
        v = rng.choice([0.0, rng.uniform(-3.0, 15.0)])
        z[j, :2] = ln.position(s) + rng.normal(0.0, 1.5, 2)
        z[j, 2:] = v * np.array([np.cos(h), np.sin(h)]) + rng.normal(0.0, 0.5, 2)
    return z


def test_crossing_candidates_are_the_numpy_candidates():
    rng = np.random.default_rng(4)
    vc = VehicleConfig()
    seen_ahead, seen_used, total = set(), 0, 0
    for seed in range(300):
        n = 1 + seed % 10
        eps = tuple(rng.uniform(0.0, 1.0, 4) * (seed % 5 != 0))
        spare = float(rng.choice([0.0, 0.2, rng.uniform(0.0, 4.0)]))
        cfg = BarrierConfig(
            epsilon=eps, cross_range=float(rng.choice([80.0, 30.0])), commit_spare=spare
        )
        lane = LANES[seed % len(LANES)]
        s_e = float(rng.uniform(-2.0, ROAD.lanes[lane].length))
        state = np.array([0.0, 0.0, 0.0, rng.choice([0.0, rng.uniform(-1.0, 15.0)])])
        ego = EgoView(state, int(rng.integers(n + 1)), lane, s_e, 0.0, False)
        case = np.where(rng.random(n) < 0.2, 0, -1).astype(np.int64)
        used = reports = None
        if seed % 3 == 0:
            used = rng.random(n) < 0.5
            reports = np.where(rng.random((n, len(ROAD.lanes))) < 0.15, 0.9, 0.0)
        seen = Seen(_scene(rng, n), np.zeros(n, dtype=np.int64), None, reports)
        ctx = SelectContext(ROAD, cfg, vc)
        ref, ref_free = _candidates_numpy(ego, seen, ctx, Marks(case.copy(), used))
        got, free = _candidates(ego, seen, ctx, Marks(case.copy(), used))
        assert np.array_equal(free, ref_free)
        assert [(c.j, c.conflict, c.approach, c.ahead, c.sure) for c in got] == ref, seed
        seen_ahead |= {(c.ahead, c.sure) for c in got}
        seen_used += sum(used is not None and bool(used[c.j]) for c in got)
        total += len(got)
    both = {(True, True), (True, False), (False, False)}  # sure implies ahead
    assert total > 100 and seen_ahead == both and seen_used > 10, (total, seen_used, seen_ahead)


def test_max_curvature_and_clear_time_are_the_python_forms():
    rng = np.random.default_rng(5)
    for lane in ROAD.lanes:
        for _ in range(20):
            s0 = rng.uniform(-5.0, lane.length)
            s1 = s0 + rng.choice([0.0, rng.uniform(0.0, 60.0)])
            assert max_curvature(lane.cum_s, lane.kappa, s0, s1) == lane.max_curvature(s0, s1)
    for _ in range(500):
        d, v = rng.uniform(-1.0, 60.0), rng.uniform(-2.0, 20.0)
        accel, cap = rng.uniform(0.5, 3.0), rng.choice([np.inf, rng.uniform(0.5, 20.0)])
        assert clear_time_nb(d, v, accel, cap) == clear_time(d, v, accel, cap)
    assert clear_time_nb(-1.0, 5.0, 2.0, 10.0) == 0.0  # nothing to cover
