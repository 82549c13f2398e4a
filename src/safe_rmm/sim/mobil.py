"""MOBIL lane-change decisions for IDM HDVs (Kesting, Treiber & Helbing 2007).

A change from the current lane to a neighbour lane happens when

    a~_c - a_c + p (a~_n - a_n + a~_o - a_o) > threshold   and   a~_n >= -b_safe,

with c the changer, n its new follower and o its old follower, accelerations from IDM.
"""

from __future__ import annotations

import numpy as np

from safe_rmm.sim.tracking import idm_accel


def _neighbours(world, lane: int, s_i: float, skip: int) -> tuple[int, float, int, float]:
    """Leader and follower of position ``s_i`` on ``lane``: (lead, gap, follow, gap).

    A vehicle counts when its body is inside the lane corridor or it is assigned to ``lane``
    (changing into it), so that two vehicles never start a change into the same gap at once.
    """
    ln = world.road.lanes[lane]
    s, d = ln.to_frenet(world.state[:, :2])
    inside = (np.abs(d) < 0.5 * (ln.width + world.width)) | (world.lane == lane)
    lead, lgap, fol, fgap = -1, 1e9, -1, 1e9
    for j in np.nonzero(inside)[0]:
        if j == skip:
            continue
        ds = s[j] - s_i
        g = abs(ds) - 0.5 * (world.length[j] + world.length[skip])
        if ds > 0 and g < lgap:
            lead, lgap = int(j), g
        elif ds <= 0 and g < fgap:
            fol, fgap = int(j), g
    return lead, lgap, fol, fgap


def _acc(world, drivers, i: int, lead: int, gap: float) -> float:
    """IDM acceleration of vehicle ``i`` behind ``lead`` at ``gap`` (CAVs modelled as IDM too)."""
    p = drivers.idm
    k = np.nonzero(drivers.idx == i)[0]
    v0 = drivers.v_des[k[0]] if len(k) else world.road.lanes[world.lane[i]].speed_limit
    v_lead = world.state[lead, 3] if lead >= 0 else 0.0
    return float(
        idm_accel(world.state[i, 3], v_lead, gap, v0, p[0], p[1], p[2], p[3], p[4], lead >= 0)
    )


def mobil_step(drivers, world, eligible: np.ndarray) -> None:
    """Start at most one lane change per eligible HDV that is not already changing lanes.

    Args:
        drivers: the :class:`~safe_rmm.sim.drivers.HdvDrivers` (its lane-change state is set).
        eligible: (m,) bool per HDV of ``drivers``: may change lanes (the IDM drivers).
    """
    cfg = drivers.cfg
    for k, i in enumerate(drivers.idx):
        changing = world.time - drivers.lc_t0[k] < cfg.lane_change_time and drivers.lc_d0[k] != 0
        if not eligible[k] or changing or world.crashed[i]:
            continue
        cur = world.road.lanes[world.lane[i]]
        if not cur.change_range[0] <= world.s[i] <= cur.change_range[1]:
            continue
        a_c = _acc(world, drivers, i, int(world.leader[i]), float(world.gap[i]))
        _, _, old_f, old_fg = _neighbours(world, cur.id, world.s[i], i)
        best, best_gain = -1, cfg.mobil_threshold
        for target in (cur.left, cur.right):
            if target < 0:
                continue
            s_t = float(world.road.lanes[target].to_frenet(world.state[i, :2])[0])
            lead, lgap, fol, fgap = _neighbours(world, target, s_t, i)
            if min(lgap, fgap) < 0:
                continue  # no room
            a_c_new = _acc(world, drivers, i, lead, lgap)
            gain = a_c_new - a_c
            if fol >= 0:
                a_n = _acc(world, drivers, fol, lead, lgap + fgap + world.length[i])
                a_n_new = _acc(world, drivers, fol, i, fgap)
                if a_n_new < -cfg.mobil_b_safe:
                    continue
                gain += cfg.mobil_politeness * (a_n_new - a_n)
            if old_f >= 0:
                a_o = _acc(world, drivers, old_f, i, old_fg)
                a_o_new = _acc(
                    world,
                    drivers,
                    old_f,
                    int(world.leader[i]),
                    old_fg + float(world.gap[i]) + world.length[i],
                )
                gain += cfg.mobil_politeness * (a_o_new - a_o)
            if gain > best_gain:
                best, best_gain = target, gain
        if best >= 0:
            world.set_lane(i, best)
            drivers.lc_d0[k] = world.d[i]
            drivers.lc_t0[k] = world.time
