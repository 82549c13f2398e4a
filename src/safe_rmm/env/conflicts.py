"""The conflict block of the observation (``observation.conflict_features``): what a CAV needs
to decide its right-of-way intent (:mod:`safe_rmm.control.order`).

For each of the k observed vehicles (the slots of :func:`~safe_rmm.env.base_features.observe`),
``PER_CONFLICT`` features:

0. it shares a conflict point ahead with the ego: the nearest point of the ego's lane with a
   lane the vehicle is reported on (V2V for CAVs, map-matched V2I for HDVs;
   :mod:`safe_rmm.env.perception`) that the ego has not passed (by ``(L + W)/2 +
   clearance``) and that lies within ``cross_range``; for a CAV also one that the CAV has not
   passed (its own arc length, a V2V message like the commitment bit);
1. the ego's arc-length distance to that point / ``pos_scale`` (exact, the ego's own state);
2. the vehicle's straight-line distance from its *perceived* position to the point /
   ``pos_scale``: 1-Lipschitz in the position, so a perception box of half-width e moves it by
   at most ``sqrt(2) e / pos_scale`` (:func:`~safe_rmm.env.observation.noise_scale`);
3. its intent: ``1 - q / (L - 1)`` for a CAV at level q (1 go .. 0 yield; V2V), 1 for an HDV
   (HDVs never yield).

Every feature but 2 is exact (own state or V2V/V2I messages). A slot without a shared conflict
has zeros in 1..3; an absent slot is all zeros.
"""

from __future__ import annotations

import numpy as np

from safe_rmm.control.road_conflicts import lane_conflicts
from safe_rmm.env.observation import PER_CONFLICT
from safe_rmm.sim.world import CAV


def conflict_block(
    world,
    slots: np.ndarray,
    perceived: np.ndarray,
    on_lane: np.ndarray,
    intent: np.ndarray,
    levels: int,
    pos_scale: float,
    clear: float,
    cross_range: float,
) -> np.ndarray:
    """(n_cav, k * PER_CONFLICT) float32 conflict block of every CAV.

    Args:
        world: the world (exact ego states, lanes, arc lengths, kinds).
        slots: (n_cav, k) world index in each observed slot (-1: absent).
        perceived: (n_cav, n, 4) perceived (x, y, vx, vy).
        on_lane: (n, n_lanes) bool, the lanes every vehicle is reported on.
        intent: (n_cav,) intent level of each CAV (0 under ``paper``); levels: L.
        pos_scale: distance normaliser [m]; clear: past a point by this [m];
        cross_range: conflicts farther ahead of the ego are ignored [m].
    """
    n_cav, k = slots.shape
    out = np.zeros((n_cav, k * PER_CONFLICT), dtype=np.float32)
    road, cav_pos = world.road, world.cav_pos
    for c in range(n_cav):
        i = int(world.cav_idx[c])
        lane, s_i = int(world.lane[i]), float(world.s[i])
        ahead = [
            (s_e, o, s_o)
            for o, s_e, s_o, _w in lane_conflicts(road, lane)
            if s_i <= s_e + clear and s_e - s_i <= cross_range
        ]
        if not ahead:
            continue
        for r in range(k):
            j = int(slots[c, r])
            if j < 0:
                continue
            cav = world.kind[j] == CAV
            hits = [
                (s_e, o, s_o)
                for s_e, o, s_o in ahead
                if on_lane[j, o] and (not cav or (world.lane[j] == o and world.s[j] <= s_o + clear))
            ]
            if not hits:
                continue
            s_e, o, s_o = min(hits)
            point = road.lanes[o].position(s_o)
            base = PER_CONFLICT * r
            out[c, base] = 1.0
            out[c, base + 1] = (s_e - s_i) / pos_scale
            out[c, base + 2] = (
                np.hypot(perceived[c, j, 0] - point[0], perceived[c, j, 1] - point[1]) / pos_scale
            )
            out[c, base + 3] = 1.0 - intent[cav_pos[j]] / (levels - 1) if cav else 1.0
    return out
