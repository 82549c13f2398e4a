"""The CBF shield's barrier rows (:mod:`~safe_rmm.control.shield`), from PERCEIVED states only:
CAV ``k``'s view of every lane (lane membership, along-lane position and speed, the robust
error scale), MCP's lane barriers ``h = gap - SD`` to the front and rear vehicle of each lane
its body overlaps, and the conflict-point barriers (*yield* or *go first*, the CAV-CAV order,
and under the coordinated action set the certification of a *go* that reorders it).
"""

from __future__ import annotations

import numpy as np

from safe_rmm.control.base import Scene
from safe_rmm.control.order import ranks
from safe_rmm.control.shield_config import ShieldConfig
from safe_rmm.control.shield_qp import BarrierRow
from safe_rmm.sim.road import project_points


class ShieldRows:
    """The barrier rows of :class:`~safe_rmm.control.shield.CbfShield`, which sets ``cfg``.

    :meth:`rows` sets, for the call: ``h_enter``, the smallest barrier on a lane being entered
    (for MCP's mask), and ``refused``, whether a go of the shared intents was refused.
    """

    cfg: ShieldConfig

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
    """A CAV's :meth:`ShieldRows._priority` under the coordinated set: the shared intent level
    (0 *go* .. L-1 *yield*) ranks right after commitment, before arrival time and index."""
    return (priority[0], int(level), *priority[1:])
