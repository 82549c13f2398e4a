"""CBF safety shield on the PID command: the low level of MCP (docs/algorithm-notes.md §3.1).

For CAV k, once per tick, a QP filter over (a [m/s^2], phi [rad], one slack per barrier)::

    min 1/2 w_a (a - a_cmd)^2 + 1/2 w_phi (phi - phi_cmd)^2 + sum_i rho_i (zeta_i + zeta_i^2 / 2)
    s.t. dh_i/dt + eta h_i >= -zeta_i,  0 <= zeta_i <= zeta_max_i,  a, phi within their limits

set up once with OSQP (fixed sparsity), only its data updated. Lane barriers are MCP's
``h = gap - SD``, ``SD = tau v_b + kappa (v_b^2 - v_f^2) / (2 b) + d0`` (bumper gap, back vehicle
b, front f, b = |a_min|); along a lane ds_e/dt = v cos(e_psi) - k_phi phi, ``k_phi = v^2 t_s
sin(e_psi) / L`` (steering enters as in the notes' L_g h = [.., v sin psi]; the QP may move phi by
at most ``steer_band`` from the PID's, as MCP bounds beta: unbounded, turning the car away from
the lane is the cheapest way to slow ds/dt and drives it off the road). The front vehicle's
acceleration is not perceived: ``lead_accel`` (default 0). Barriers, from PERCEIVED states only:

* own lane (and any lane the body still overlaps): front hard, rear soft (no bound; braking is
  the wrong answer to a vehicle closing from behind); the lane being entered: both hard;
* conflict points (``Road.conflicts_of``) with vehicle j: *yield*, stop before the point,
  ``h = (d_e - c_e) - SD(v, 0)``; or *go first*, ``h = d_j - v_j ((d_e + c_e) / v + tau) - d0c``
  (j must not arrive before the ego clears, dh/dt = v_j (d_e + c_e) a / v^2). Against an HDV
  (never assumed to yield) the ego goes first if that barrier holds or it can no longer stop;
  between CAVs an order both agree on (:meth:`CbfShield._priority`) decides who yields.
  Under the coordinated action set (``Scene.intent``, :mod:`safe_rmm.control.order`) the shared
  intent level ranks right after commitment; a *go* that reorders that rule is certified by the
  other CAV's yield barrier in the worst case of its box (it can still stop before the point)
  and otherwise refused (the CAV yields this tick, ``info["intent"] = "refused"``). The other
  CAV computes the same order from the same messages and yields, so a refusal only adds a
  constraint: the two never both go first.
* other CAVs are placed longitudinally from perception, laterally (lane, reference offset) from
  their shared plan (V2V). The controller around it and MCP's masking of infeasible
  behaviours are in :mod:`safe_rmm.control.shielded_pid`.

Robust variant (``robust=True``): every perceived state lies within ``error_bound`` (inf-norm on
x, y, vx, vy); each barrier takes the exact worst vertex (it is monotone in the other vehicle's
along-lane position and speed): front vehicles closer and slower, rear and crossing ones closer
and faster, by ``eps (|cos h| + |sin h|)``, and an HDV counts on every lane its box can reach.
Deviations from MCP's CARLA values: ``kappa = 1`` (with kappa < 1, h >= 0 is not control invariant
behind a stopped obstacle above v = tau b / (1 - kappa): 3.9 m/s for 0.4) and d0 is a bumper gap.
"""

from __future__ import annotations

import time
from typing import NamedTuple

import numpy as np
import osqp
from pydantic import Field
from scipy import sparse

from safe_rmm.config import Frozen
from safe_rmm.control.base import Scene
from safe_rmm.control.order import ranks
from safe_rmm.errors import SolveInterrupted
from safe_rmm.robustness import PERCEPTION_BOUND
from safe_rmm.sim.road import project_points


class ShieldConfig(Frozen):
    """Barrier, robustness and QP parameters (SI units)."""

    tau: float = Field(0.4, ge=0, description="time headway in the safe distance [s]")
    kappa: float = Field(1.0, ge=0, description="weight of the braking distances (MCP 0.4)")
    d0: float = Field(4.0, ge=0, description="standstill bumper gap [m]")
    d0_conflict: float = Field(2.0, ge=0, description="standstill gap at conflict points [m]")
    eta: float = Field(0.95, gt=0, description="class-K gain of dh/dt + eta h >= 0 [1/s]")
    t_s: float = Field(0.05, ge=0, description="steering look-ahead in k_phi [s]")
    steer_band: float = Field(0.02, ge=0, description="max |phi - phi_cmd| the QP may use [rad]")
    slack_max: float = Field(1.0, ge=0, description="bound of a hard barrier's slack [m/s]")
    slack_weight: float = Field(100.0, gt=0, description="rho of hard slacks (MCP: 1e4 zeta)")
    soft_weight: float = Field(1.0, gt=0, description="rho of soft (own-lane rear) slacks")
    w_accel: float = Field(1.0, gt=0, description="weight of (a - a_cmd)^2 [s^4/m^2]")
    w_steer: float = Field(10.0, gt=0, description="weight of (phi - phi_cmd)^2 [1/rad^2]")
    lead_accel: float = Field(0.0, le=0, description="front vehicle's assumed a [m/s^2]")
    robust: bool = Field(False, description="worst case over the perception error box")
    error_bound: float | None = Field(
        None,
        ge=0,
        description="eps [m, m/s]; None: safe_rmm.robustness.PERCEPTION_BOUND; in a run "
        "config: max(robustness.epsilon)",
    )
    horizon: float = Field(80.0, gt=0, description="neighbour search distance [m]")
    conflict_clear: float = Field(1.0, ge=0, description="extra clearance at conflicts [m]")
    corridor_margin: float = Field(0.0, ge=0, description="widening of lane membership [m]")
    lc_decel: float = Field(2.0, ge=0, description="braking a lane change may need [m/s^2]")
    max_rows: int = Field(10, ge=2, le=40, description="barrier rows in the QP")

    @property
    def eps(self) -> float:
        """Effective perception error bound [m, m/s] (0 for the non-robust shield)."""
        bound = PERCEPTION_BOUND if self.error_bound is None else self.error_bound
        return bound if self.robust else 0.0


class BarrierRow(NamedTuple):
    """One barrier row of the filter QP: ``g_a a + g_phi phi + zeta >= rhs`` with the slack
    ``0 <= zeta <= zeta_max`` at cost ``rho`` (hard rows: ``zeta_max = slack_max``; soft ones:
    inf); ``h`` is the barrier value now, ``tag`` names the row (``front:j``, ``rear:j``,
    ``rear!:j`` on a lane being entered, ``first:j@lane``, ``yield:j@lane``)."""

    g_a: float
    g_phi: float
    rhs: float
    zeta_max: float
    rho: float
    h: float
    tag: str


NO_ROW = BarrierRow(0.0, 0.0, 0.0, 0.0, 0.0, np.inf, "")


class _Qp:
    """The filter QP with ``m`` barrier rows, set up once; ``solve`` only updates its data.

    Variables (a, phi, zeta_1..m); rows: the input box, the m barriers, the m slack bounds. A
    slack costs rho (zeta + zeta^2 / 2): exact for rho above the multipliers (about |a| here),
    and far better conditioned for ADMM than MCP's 1e4 zeta with no quadratic term.
    """

    def __init__(self, m: int, cfg: ShieldConfig) -> None:
        self.m, n = m, 2 + m
        pat = np.zeros((2 + 2 * m, n))
        pat[0, 0] = pat[1, 1] = 1.0
        pat[2 : 2 + m, 2:] = pat[2 + m :, 2:] = np.eye(m)
        self.dense = pat.copy()  # barrier columns (a, phi) are overwritten on every solve
        pat[2 : 2 + m, :2] = 1.0
        a = sparse.csc_matrix(pat)
        self.rows = a.indices.copy()
        self.cols = np.repeat(np.arange(n), np.diff(a.indptr))
        self.w = np.r_[cfg.w_accel, cfg.w_steer]
        p = sparse.diags(np.r_[self.w, np.ones(m)]).tocsc()
        self.solver = osqp.OSQP()
        self.solver.setup(
            p,
            np.zeros(n),
            a,
            np.zeros(2 + 2 * m),
            np.ones(2 + 2 * m),
            verbose=False,
            eps_abs=1e-4,
            eps_rel=1e-4,
            max_iter=4000,
            polishing=True,
        )

    def solve(self, rows: list[BarrierRow], cmd, lo, hi) -> tuple[np.ndarray, bool, str]:
        """The filtered command: returns ((a, phi), ok, status); the first ``m`` rows are used."""
        m, k = self.m, min(len(rows), self.m)
        r = np.zeros((m, 5))
        r[:, 2] = -np.inf
        if k:
            r[:k] = [(w.g_a, w.g_phi, w.rhs, w.zeta_max, w.rho) for w in rows[:k]]
        self.dense[2 : 2 + m, :2] = r[:, :2]
        rho = np.where(np.isfinite(r[:, 2]), r[:, 4], 0.0)
        q, px = np.zeros(2 + m), np.empty(2 + m)
        q[:2], q[2:] = -self.w * np.asarray(cmd, float), rho
        px[:2], px[2:] = self.w, rho + 1e-6
        lo_b, up_b = np.zeros(2 + 2 * m), np.full(2 + 2 * m, np.inf)
        lo_b[:2], up_b[:2], lo_b[2 : 2 + m], up_b[2 + m :] = lo, hi, r[:, 2], r[:, 3]
        self.solver.update(q=q, Px=px, l=lo_b, u=up_b, Ax=self.dense[self.rows, self.cols])
        res = self.solver.solve(raise_error=False)
        if res.info.status_val == osqp.SolverStatus.OSQP_SIGINT:
            raise SolveInterrupted("OSQP: shield solve interrupted by SIGINT")
        ok = res.info.status_val == osqp.SolverStatus.OSQP_SOLVED
        return (np.asarray(res.x[:2]) if ok else np.asarray(cmd, float)), ok, res.info.status


class CbfShield:
    """``certify(scene, k, command) -> (command, ok)`` for CAV ``k`` (safe-control-gym style)."""

    def __init__(self, cfg: ShieldConfig | None = None) -> None:
        self.cfg = cfg or ShieldConfig()
        self.qp = _Qp(self.cfg.max_rows, self.cfg)
        self.last: dict = {}
        self.refused = False  # set by rows(): a go of the shared intents was refused

    def reset(self) -> None:
        """A fresh OSQP workspace, so no warm start crosses from one episode to the next."""
        self.qp = _Qp(self.cfg.max_rows, self.cfg)
        self.last = {}

    def certify(
        self, scene: Scene, k: int, command, lane: int | None = None, a_floor: float | None = None
    ) -> tuple[np.ndarray, bool]:
        """Filter ``command`` (a, phi) of CAV ``k`` for reference ``lane`` (default: its own),
        with the acceleration bounded below by ``a_floor`` (default: a_min) [m/s^2].

        Returns the safe command (the input when no barrier is active) and whether the QP had a
        clean optimum; on failure the input command comes back with ``ok = False``.
        """
        t0 = time.perf_counter()
        rows = self.rows(scene, k, scene.refs[k].lane if lane is None else lane)
        rows.sort(key=lambda r: (r.zeta_max > self.cfg.slack_max, r.h))  # hard first, lowest h
        vc, band = scene.vehicle, self.cfg.steer_band
        cmd = np.clip(
            np.asarray(command, float), [vc.a_min, -vc.steer_max], [vc.a_max, vc.steer_max]
        )
        lo = [
            vc.a_min if a_floor is None else max(a_floor, vc.a_min),
            max(cmd[1] - band, -vc.steer_max),
        ]
        hi = [vc.a_max, min(cmd[1] + band, vc.steer_max)]
        cmd[0] = max(cmd[0], lo[0])
        u, ok, status = self.qp.solve(rows, cmd, lo, hi)
        worst = min(rows, key=lambda r: r.h, default=NO_ROW)
        self.last = {
            "status": status,
            "n_barriers": len(rows),
            "h_min": float(worst.h),
            "critical": worst.tag,
            "solve_time": time.perf_counter() - t0,
            "engaged": bool(ok and np.abs(u - cmd).max() > 1e-3),
        }
        return u, ok

    def feasible(self, scene: Scene, k: int, lane: int, a_floor: float | None = None) -> bool:
        """Whether CAV ``k``'s shield problem for reference ``lane`` has a solution."""
        return self.certify(scene, k, (0.0, 0.0), lane, a_floor)[1]

    # ------------------------------------------------------------------ barriers
    def rows(self, scene: Scene, k: int, lane: int) -> list[BarrierRow]:
        """Barrier rows of CAV ``k`` on ``lane``."""
        road = scene.road
        best: dict[str, BarrierRow] = {}
        self._b = -scene.vehicle.a_min  # braking capability b of every vehicle [m/s^2]
        self._view = self._seen(scene, k)  # used by _ego_on and _track during this call
        self.h_enter = np.inf  # smallest barrier on a lane being entered (for the mask)
        self.refused = False  # a go of the shared intents refused by _conflict_rows
        for j, ln in enumerate(road.lanes):
            ego = self._ego_on(scene, k, j)
            half = 0.5 * (ln.width + scene.width[scene.ego_index[k]])
            if j != lane and (abs(ego[1]) >= half or ego[4] < 0.85 or ego[0] > ln.length):
                continue  # the body does not overlap lane j along it
            entering = j == lane and abs(ego[1]) > 0.5
            for r in self._lane_rows(scene, k, j, ego, entering):
                self.h_enter = min(self.h_enter, r.h) if entering else self.h_enter
                if r.tag not in best or r.h < best[r.tag].h:
                    best[r.tag] = r  # the same vehicle seen on overlapping lanes: keep the worst
        return list(best.values()) + self._conflict_rows(scene, k, lane)

    def _ego_on(self, scene: Scene, k: int, lane: int) -> tuple[float, ...]:
        """Ego (s, d, ds/dt, k_phi, cos e_psi) on ``lane``."""
        s, d, h = (a[lane, scene.ego_index[k]] for a in self._view[4:])
        psi, v = scene.ego[k, 2:4]
        e_psi = psi - h
        k_phi = v * v * self.cfg.t_s * np.sin(e_psi) / scene.vehicle.wheelbase
        return float(s), float(d), float(v * np.cos(e_psi)), float(k_phi), float(np.cos(e_psi))

    def _seen(self, scene: Scene, k: int) -> tuple[np.ndarray, ...]:
        """CAV ``k``'s view on every lane: (s, v_along, err_scale, member, s, d, heading), (L, n).

        A vehicle is a member of every lane whose corridor (robust: widened by the lateral error
        bound, for HDVs) holds it; one outside every corridor
        (perceived off the road) is matched to the nearest lane; oncoming ones are dropped.
        Another CAV's lateral position comes from its shared plan (lane and reference offset,
        V2V), its longitudinal one from perception; it is a member of its (target) lane.
        """
        lanes, per = scene.road.lanes, scene.others[k]
        xy = np.array(per[:, :2])
        for kj, j in enumerate(scene.ego_index):
            if kj != k:
                ln, ref = lanes[scene.ego_lane[kj]], scene.refs[kj]
                s_j = ln.to_frenet(xy[j])[0]
                xy[j] = ln.position(s_j, ref.d_ref(s_j))
        s, d, h = (
            np.array(a)
            for a in zip(*(project_points(xy, ln.points, ln.cum_s) for ln in lanes), strict=True)
        )
        c, sn = np.cos(h), np.sin(h)
        v = per[None, :, 2] * c + per[None, :, 3] * sn
        scale = self.cfg.eps * (np.abs(c) + np.abs(sn))
        widths = np.array([ln.width for ln in lanes])[:, None]
        ends = np.array([ln.length for ln in lanes])[:, None]
        excess = np.abs(d) - 0.5 * (widths + scene.width[None, :])
        on_road = (s > -5.0) & (s < ends + 5.0)
        lateral = scale.copy()  # robust: every lane the error box can reach (not for CAVs,
        lateral[:, scene.ego_index] = 0.0  # whose lateral position is shared)
        member = (excess < self.cfg.corridor_margin + lateral) & on_road
        stray = np.nonzero(~member.any(axis=0) & on_road.any(axis=0))[0]
        near = np.argmin(np.where(on_road, excess, np.inf), axis=0)
        member[near[stray], stray] = True
        member &= v > -2.0 - scale
        member[scene.ego_lane, scene.ego_index] = True  # a CAV's (target) lane is shared
        member[:, scene.ego_index[k]] = False
        return s, v, scale, member, s, d, h

    def _track(self, scene: Scene, k: int, lane: int):
        """Others seen in ``lane``: (idx, s, v_along, err_scale) arrays."""
        s, v, scale, member = self._view[:4]
        idx = np.nonzero(member[lane])[0]
        return idx, s[lane, idx], v[lane, idx], scale[lane, idx]

    def _pair(self, gap, v_back, v_front, ego_back, ego, d0) -> tuple[float, float, float, float]:
        """Row of ``h = gap - SD(v_back, v_front)``; ``ego`` = (s, d, ds/dt, k_phi)."""
        cfg, b, kap = self.cfg, self._b, self.cfg.kappa
        h = gap - (cfg.tau * v_back + kap * (v_back**2 - v_front**2) / (2 * b) + d0)
        if ego_back:  # dh/dt = v_f - ds_e/dt - (tau + kappa v / b) a + k_phi phi
            g = (-(cfg.tau + kap * v_back / b), ego[3])
            drift = v_front - ego[2] + kap * v_front * cfg.lead_accel / b
        else:  # dh/dt = ds_e/dt - v_b + kappa v a / b - k_phi phi
            g, drift = (kap * v_front / b, -ego[3]), ego[2] - v_back
        return g[0], g[1], -(drift + cfg.eta * h), h

    def _lane_rows(self, scene, k, lane, ego, entering) -> list[BarrierRow]:
        cfg, rows, length = self.cfg, [], scene.length
        idx, s, v, sc = self._track(scene, k, lane)
        v_e, half_e = float(scene.ego[k, 3]), 0.5 * length[scene.ego_index[k]]
        ahead = (s >= ego[0]) & (s - ego[0] < cfg.horizon)
        if ahead.any():
            f = np.argmin(np.where(ahead, s, np.inf))
            gap = s[f] - sc[f] - ego[0] - half_e - 0.5 * length[idx[f]]
            g_a, g_p, rhs, h = self._pair(gap, v_e, max(v[f] - sc[f], 0.0), True, ego, cfg.d0)
            rows.append(
                BarrierRow(g_a, g_p, rhs, cfg.slack_max, cfg.slack_weight, h, f"front:{idx[f]}")
            )
        behind = (s < ego[0]) & (ego[0] - s < cfg.horizon)
        if behind.any():
            r = np.argmax(np.where(behind, s, -np.inf))
            gap = ego[0] - s[r] - sc[r] - half_e - 0.5 * length[idx[r]]
            g_a, g_p, rhs, h = self._pair(gap, max(v[r] + sc[r], 0.0), v_e, False, ego, cfg.d0)
            hard = (cfg.slack_max, cfg.slack_weight) if entering else (np.inf, cfg.soft_weight)
            rows.append(
                BarrierRow(g_a, g_p, rhs, *hard, h, f"rear{'!' if entering else ''}:{idx[r]}")
            )
        return rows

    def _conflict_rows(self, scene: Scene, k: int, lane: int) -> list[BarrierRow]:
        cfg, road = self.cfg, scene.road
        rank = (
            None if scene.intent is None else ranks(len(scene.kind), scene.ego_index, scene.intent)
        )
        ego = self._ego_on(scene, k, lane)
        i_e, v_e, b = scene.ego_index[k], float(scene.ego[k, 3]), -scene.vehicle.a_min
        cav_lane = dict(zip(scene.ego_index.tolist(), scene.ego_lane.tolist(), strict=True))
        rows = []
        for other, sc_e, sc_o in road.conflicts_of(lane):
            d_e = sc_e - ego[0]
            c_e = 0.5 * (scene.length[i_e] + road.lanes[other].width) + cfg.conflict_clear
            if not -c_e < d_e < cfg.horizon:
                continue
            committed = d_e - c_e < cfg.tau * v_e + v_e**2 / (2 * b)
            for j, s_j, v_j, sc in zip(*self._track(scene, k, other), strict=True):
                if cav_lane.get(j, other) != other:
                    continue  # a CAV shares its path: it is not on this movement
                c_o = 0.5 * (scene.length[j] + road.lanes[lane].width) + cfg.conflict_clear
                d_o, v_o = sc_o - s_j - sc, max(v_j + sc, 0.0)  # worst case: closer, faster
                if d_o + 2 * sc < -c_o or d_o > cfg.horizon:
                    continue  # it has cleared the point (in every consistent state), or is far
                first = self._first(d_o - c_o, v_o, d_e + c_e, v_e)
                if j in cav_lane:
                    kj = int(np.searchsorted(scene.ego_index, j))
                    mine = self._priority(d_e - c_e, v_e, b, i_e)
                    theirs = self._priority(sc_o - scene.ego_s[kj] - c_o, scene.ego[kj, 3], b, j)
                    if rank is None:
                        if mine < theirs:
                            continue  # the other CAV yields to us
                    elif _by_level(mine, rank[i_e]) < _by_level(theirs, rank[j]):
                        if mine < theirs or self._can_yield(d_o - c_o, v_o, ego):
                            continue  # the other CAV yields to us (and can, in the worst case)
                        self.refused = True  # a go the levels gain, refused: yield this tick
                elif committed or first[3] >= 0.0:
                    rows.append(
                        BarrierRow(
                            *first[:3],
                            cfg.slack_max,
                            cfg.slack_weight,
                            first[3],
                            f"first:{j}@{other}",
                        )
                    )
                    continue
                y = self._pair(d_e - c_e, v_e, 0.0, True, ego, cfg.d0_conflict)
                rows.append(
                    BarrierRow(*y[:3], cfg.slack_max, cfg.slack_weight, y[3], f"yield:{j}@{other}")
                )
        return rows

    def _can_yield(self, d_o: float, v_o: float, ego) -> bool:
        """Whether a vehicle ``d_o`` m before a conflict at ``v_o`` (the worst case of its box)
        can still stop before it: its yield barrier ``d_o - SD(v_o, 0)`` is >= 0 now."""
        return self._pair(d_o, v_o, 0.0, True, ego, self.cfg.d0_conflict)[3] >= 0.0

    def _first(
        self, d_o: float, v_o: float, d_clear: float, v_e: float
    ) -> tuple[float, float, float, float]:
        """Go-first row: j (``d_o`` m from the entry at ``v_o``) arrives after the ego clears."""
        cfg, v = self.cfg, max(v_e, 0.5)
        h = d_o - v_o * (d_clear / v + cfg.tau) - cfg.d0_conflict
        return v_o * d_clear / v**2, 0.0, -cfg.eta * h, h

    def _priority(self, d: float, v: float, b: float, i: int) -> tuple:
        """Conflict order of a CAV (smaller first): committed (cannot stop before the entry ``d``
        m ahead), then arrival time, then index; from own exact states shared over V2V."""
        return (d >= self.cfg.tau * v + v * v / (2 * b), d / max(v, 1.0), i)


def _by_level(priority: tuple, level: int) -> tuple:
    """A CAV's :meth:`CbfShield._priority` under the coordinated set: the shared intent level
    (0 *go* .. L-1 *yield*) ranks right after commitment, before arrival time and index."""
    return (priority[0], int(level), *priority[1:])
