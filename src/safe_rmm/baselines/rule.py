"""RULE: the rule-based high-level planner of the paper's benchmark (SPEC 7, notes 3.2).

CAV k reads only its exact own state, the perceived states ``env.perceived[k]`` (n, 4) =
(x, y, vx, vy) of the others, the road, its lane and arc length, the vehicle kinds (the
observation's HDV flags) and its action mask. Perceived positions and speeds are shifted by the
error bounds (``epsilon`` [m], ``epsilon_speed`` [m/s], projected on the lane) toward the worst
case.

* **Safe sequencing at conflict points.** For each vehicle j that may be on a lane crossing or
  merging the ego's lane and may not have passed the point, an action is safe when, under the
  ego's predicted profile for it, the ego goes *first* (it clears the point before the *earliest*
  j, shifted toward the point with its speed raised, comes within ``clear + phi_s v_j + delta_s``
  of it) or *second* (the *latest* j, shifted away and slower, has cleared the point before the
  ego comes within ``clear + phi_s v_ego + delta_s``). HDVs keep their speed and never yield; CAVs
  may accelerate at ``a_max``. The ego takes the fastest safe action of KEEP_LANE_MAX,
  KL_{k-1} .. KL_0; with none, the fastest one free of overlap at the perceived states
  (``nominal_fallback``), else KL_0 (hold / stop before the point) or, when it can no longer stop
  before the point, KEEP_LANE_MAX (hurry through).
  Between CAVs the lower world index has priority: it ignores CAV j unless j, seen in j's most
  favourable way, could conclude that it goes first (then the ego may only go second). Within the
  error bounds this is implied by j's own worst-case test, so two CAVs never both claim a point.
  With ``cav_order = "first_come"`` (the default ``auto`` picks it on ``intersection_dense``,
  the index elsewhere) priority at a point goes to the CAV that reaches it first, at ``a_max``
  from its own exact state (a V2V message; ties: the lower index), so both CAVs of a pair
  compute the same priority; everything else, the safe-headway test included, is unchanged.
* **Car following.** Behind a (worst-case) leader the throttle is capped by IDM (the throttle
  levels cannot brake; the low-level controller does).
* **MOBIL** (Kesting et al. 2007) on lanes without conflict points ahead, among the lane changes
  the mask allows: change if ``a~_c - a_c + p (a~_n - a_n + a~_o - a_o) >= threshold`` and
  ``a~_n >= -b_safe``, with the notes' kinematic estimates ``clip((min(v_lim, gap / T) - v) /
  tau, a_min, a_max)`` (HDV followers count 0) and worst-case gaps of at least ``delta_s +
  phi_s * closing speed`` in front and behind.

Construct as ``RulePolicy(env, RuleConfig(...))``; the low-level controller is the env's. The
sequencing at a conflict point is :mod:`~safe_rmm.baselines.sequencing`, the parameters are
:mod:`~safe_rmm.baselines.rule_config`.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from safe_rmm.baselines.rule_config import RuleConfig
from safe_rmm.baselines.sequencing import Conflict, choose, ego_profiles, may_claim, reach_time
from safe_rmm.control.actions import CHANGE_LANE_LEFT, CHANGE_LANE_RIGHT, FIRST_LEVEL, KEEP_LANE_MAX
from safe_rmm.control.lanes import lane_table
from safe_rmm.control.planner_kernels import speed_cap
from safe_rmm.sim.road import project_points
from safe_rmm.sim.tracking import idm_accel
from safe_rmm.sim.world import CAV


def kinematic_accel(
    v: float, gap: float, v_limit: float, cfg: RuleConfig, a_min: float, a_max: float
) -> float:
    """The notes' estimate [m/s^2] at ``v`` [m/s] behind a bumper gap ``gap`` [m] (inf: free)."""
    target = min(v_limit, max(gap, 0.0) / cfg.follow_headway)
    return float(np.clip((target - v) / cfg.relax_time, a_min, a_max))


class RulePolicy:
    """The RULE high-level policy (``reset(seed)``, ``act(observations) -> {agent: action}``)."""

    name = "rule"

    def __init__(self, env, cfg: RuleConfig | None = None) -> None:
        self.env, self.cfg = env, cfg or RuleConfig()
        self._caps: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # the env's road is fixed

    def reset(self, seed: int | None = None) -> None:
        pass

    def act(self, observations: dict) -> dict:
        return {
            a: self.decide(k, np.asarray(observations[a]["action_mask"]))
            for k, a in enumerate(self.env.possible_agents)
            if a in observations
        }

    def decide(self, k: int, mask: np.ndarray) -> int:
        """Action of CAV ``k`` given its action mask (n_actions,)."""
        env, cfg, w = self.env, self.cfg, self.env.world
        vc, n_lv, road = env.cfg.vehicle, env.cfg.planner.throttle_levels, env.layout.road
        i, others = int(w.cav_idx[k]), env.perceived[k]
        lane, s_e, v_e = int(w.lane[i]), float(w.s[i]), float(w.state[i, 3])
        clear = 0.5 * (vc.length + vc.width) + cfg.clearance
        v_lim = road.lanes[lane].speed_limit
        actions = [KEEP_LANE_MAX] + [FIRST_LEVEL + lv for lv in reversed(range(n_lv))]
        a_refs = [vc.a_max] + [lv / n_lv * vc.a_max for lv in reversed(range(n_lv))]
        points = [
            (o, sc, so)
            for o, sc, so in road.conflicts_of(lane)
            if sc + clear > s_e and sc - s_e < cfg.lookahead
        ]
        idx = 0
        conflicts = self._conflicts(i, s_e, v_e, points, others, clear, vc.a_max, v_lim)
        if conflicts:
            t, s, v = ego_profiles(
                s_e,
                v_e,
                a_refs,
                *self._cap(lane),
                cfg.speed_gain,
                vc.a_min,
                vc.a_max,
                cfg.horizon,
                cfg.dt,
            )
            stop = v_e**2 / (2.0 * -vc.a_min) + v_e * vc.accel_lag
            committed = s_e + stop > min(c.s_point for c in conflicts) - clear
            idx = choose(t, s, v, conflicts, cfg, clear, committed)
        lead = self._neighbours(lane, s_e, i, others)
        a_fol = (
            vc.a_max
            if lead[2] < 0
            else idm_accel(
                v_e, lead[1], lead[0], v_lim, vc.a_max, cfg.idm_b, cfg.phi_s, cfg.idm_s0, 4.0, True
            )
        )
        idx = max(idx, next((n for n, a in enumerate(a_refs) if a <= a_fol + 1e-9), n_lv))
        action = actions[idx]
        if not points:
            action = self._mobil(i, lane, v_e, others, mask, lead, v_lim) or action
        if not mask[action]:  # the nearest allowed throttle, slower first
            allowed = [a for a in actions[idx:] + actions[:idx][::-1] if mask[a]]
            action = allowed[0] if allowed else int(np.flatnonzero(mask)[0])
        return int(action)

    def _project(self, lane: int, others: np.ndarray):
        """(s, d, v_along, e_s, e_v), each (n,), of the perceived ``others`` on ``lane``."""
        ln = self.env.layout.road.lanes[lane]
        s, d, h = project_points(np.ascontiguousarray(others[:, :2]), ln.points, ln.cum_s)
        c, sn = np.cos(h), np.sin(h)
        box = np.abs(c) + np.abs(sn)  # an error box of half-width 1 seen along the lane
        v_along = c * others[:, 2] + sn * others[:, 3]
        return s, d, v_along, self.cfg.epsilon * box, self.cfg.epsilon_speed * box

    def _conflicts(self, i, s_e, v_e, points, others, clear, a_max, v_lim) -> list[Conflict]:
        """Conflicts of the ego (world index ``i``) at ``points`` (other lane, s_ego, s_other)."""
        cfg, road, kind = self.cfg, self.env.layout.road, self.env.world.kind
        out, proj = [], {}
        for o, sc, so in points:
            if o not in proj:
                proj[o] = self._project(o, others)
            s, d, va, es, ev = proj[o]
            on = (np.abs(d) - es < 0.5 * road.lanes[o].width) & (va + ev >= 0.0)
            for j in np.flatnonzero(on):
                if j == i or so - s[j] + es[j] + clear <= 0.0:
                    continue  # the ego itself, or surely past the point
                cav = kind[j] == CAV
                c = Conflict(
                    sc,
                    so - s[j],
                    max(va[j], 0.0),
                    a_max if cav else 0.0,
                    road.lanes[o].speed_limit,
                    True,
                    es[j],
                    ev[j],
                )
                if cav and cfg.cav_priority and self._before(i, int(j), sc, so, s_e, v_e):
                    if not may_claim(c, sc - s_e, v_e, a_max, v_lim, cfg, clear):
                        continue  # CAV j yields to the ego
                    c = replace(c, ego_may_lead=False)
                out.append(c)
        return out

    def _first_come(self) -> bool:
        order = self.cfg.cav_order
        if order == "auto":
            return self.env.cfg.scenario.name == "intersection_dense"
        return order == "first_come"

    def _before(
        self, i: int, j: int, s_point: float, s_other: float, s_e: float, v_e: float
    ) -> bool:
        """True when the ego (world index ``i``) has priority over CAV ``j`` at the point
        (``s_point`` on the ego lane, ``s_other`` on j's): the index rule, or first come by the
        V2V arrival times at ``a_max`` (ties: the lower index)."""
        if not self._first_come():
            return j > i
        w, a_max = self.env.world, self.env.cfg.vehicle.a_max
        lim_e = self.env.layout.road.lanes[int(w.lane[i])].speed_limit
        lim_j = self.env.layout.road.lanes[int(w.lane[j])].speed_limit
        t_e = reach_time(s_point - s_e, v_e, a_max, lim_e)
        t_j = reach_time(s_other - float(w.s[j]), float(w.state[j, 3]), a_max, lim_j)
        return (t_e, i) < (t_j, j)

    def _neighbours(self, lane: int, s_ego: float, i: int, others: np.ndarray) -> list:
        """Worst-case [lead gap, lead speed, lead j, rear gap, rear speed, rear j] on ``lane``
        around arc length ``s_ego`` [m] (bumper gaps [m]; inf, 0, -1 when none)."""
        road, vc = self.env.layout.road, self.env.cfg.vehicle
        s, d, va, es, ev = self._project(lane, others)
        corridor = 0.5 * (road.lanes[lane].width + vc.width)
        best = [np.inf, 0.0, -1, np.inf, 0.0, -1]
        for j in np.flatnonzero((np.abs(d) < corridor) & (va > -1.0)):
            ds = s[j] - s_ego
            if j == i or abs(ds) > self.cfg.follow_range:
                continue
            gap = abs(ds) - es[j] - vc.length
            if ds > 0 and gap < best[0]:
                best[:3] = gap, max(va[j] - ev[j], 0.0), j
            elif ds <= 0 and gap < best[3]:
                best[3:] = gap, va[j] + ev[j], j
        return best

    def _cap(self, lane: int) -> tuple[np.ndarray, np.ndarray]:
        """The planner's speed cap along ``lane``: (s grid [m], v_ref [m/s]), cached."""
        if lane not in self._caps:
            road, pc = self.env.layout.road, self.env.cfg.planner
            t, grid = lane_table(road), np.arange(0.0, road.lanes[lane].length + 0.5, 0.5)
            self._caps[lane] = (
                grid,
                np.array(
                    [
                        speed_cap(
                            lane,
                            x,
                            pc.lat_accel_max,
                            t.speed_limit,
                            t.kappa_s,
                            t.kappa,
                            t.kappa_off,
                        )
                        for x in grid
                    ]
                ),
            )
        return self._caps[lane]

    def _mobil(self, i, lane, v_e, others, mask, lead, v_lim) -> int | None:
        """MOBIL lane change of the ego (CHANGE_LANE_LEFT / _RIGHT), or None to keep the lane."""
        cfg, env = self.cfg, self.env
        vc, kind, road = env.cfg.vehicle, env.world.kind, env.layout.road

        def est(v, gap):
            return kinematic_accel(v, gap, v_lim, cfg, vc.a_min, vc.a_max)

        gain_old = 0.0  # old follower (a CAV): behind the ego now, behind the ego's leader then
        if lead[5] >= 0 and kind[lead[5]] == CAV:
            gain_old = est(lead[4], lead[3] + lead[0] + vc.length) - est(lead[4], lead[3])
        best, best_gain, cur = None, cfg.threshold, road.lanes[lane]
        for action, target in ((CHANGE_LANE_LEFT, cur.left), (CHANGE_LANE_RIGHT, cur.right)):
            if target < 0 or not mask[action]:
                continue
            s_t = float(road.lanes[target].to_frenet(env.world.state[i, :2])[0])
            g_l, v_l, _, g_f, v_f, j_f = self._neighbours(target, s_t, i, others)
            if g_l < cfg.delta_s + cfg.phi_s * max(
                v_e - v_l, 0.0
            ) or g_f < cfg.delta_s + cfg.phi_s * max(v_f - v_e, 0.0):
                continue  # no safe gap
            gain = est(v_e, g_l) - est(v_e, lead[0]) + cfg.politeness * gain_old
            if j_f >= 0 and kind[j_f] == CAV:
                a_n_new = est(v_f, g_f)
                if a_n_new < -cfg.b_safe:
                    continue
                gain += cfg.politeness * (a_n_new - est(v_f, g_f + g_l + vc.length))
            if gain >= best_gain:
                best, best_gain = action, gain
        return best
