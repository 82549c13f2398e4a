"""The true-barrier safety metric: the barrier the controller keeps, measured on the truth.

An evaluation quantity, not a control one: it selects neighbours as the controller would
(:func:`safe_rmm.control.neighbours.select`), but from the TRUE state with zero perception error.
"""

from __future__ import annotations

import numpy as np

from safe_rmm.control.barrier_config import BarrierConfig
from safe_rmm.control.commitment import committed_lanes
from safe_rmm.control.neighbours import Selection, select
from safe_rmm.control.selection_inputs import ON_CENTRE, EgoView, Seen, SelectContext
from safe_rmm.env.perception import lane_reports


def select_from_world(
    world, k: int, cfg: BarrierConfig, priority: np.ndarray | None = None
) -> Selection:
    """Selection for CAV ``k`` from the TRUE state with zero error and the same lane reports
    as the controller gets (for evaluation); ``priority``: the CAV order's levels in force
    (:mod:`safe_rmm.control.order`), None for the index rule.

    The CAV counts as changing lanes while it is off both lane centres (``ON_CENTRE < |d| < w -
    ON_CENTRE``, 0.5 m): a change that the controller holds at the old centre is not one.
    """
    cfg0 = cfg.model_copy(update={"epsilon": (0.0, 0.0, 0.0, 0.0)})
    truth = np.concatenate([world.state[:, :2], world.velocity()], axis=1)
    i = int(world.cav_idx[k])
    commits = {
        int(j): committed_lanes(
            world.road,
            int(world.lane[j]),
            float(world.s[j]),
            float(world.state[j, 3]),
            cfg0,
            world.vehicle,
        )
        for j in world.cav_idx
    }
    lane = int(world.lane[i])
    changing = ON_CENTRE < abs(world.d[i]) < world.road.lanes[lane].width - ON_CENTRE
    reports = lane_reports(world) if cfg.lane_reports != "none" else None
    return select(
        EgoView(world.state[i], i, lane, float(world.s[i]), float(world.d[i]), changing),
        Seen(truth, world.kind, commits, reports, priority),
        SelectContext(world.road, cfg0, world.vehicle),
    )


def true_min_barrier(
    world, cfg: BarrierConfig | None = None, priority: np.ndarray | None = None
) -> float:
    """Smallest true barrier over all CAVs and the vehicles they are constrained against.

    Neighbours are selected as the controller would (:func:`neighbours.select`) but from the
    TRUE state with zero error; a CAV counts as changing lanes while it is off both lane
    centres (``ON_CENTRE < |d| < w - ON_CENTRE``; a held change is not one). Crashed
    CAVs and virtual stops (not vehicles) are skipped. Returns ``inf`` when no CAV has a
    constrained vehicle. ``priority`` as in :func:`select_from_world`.
    """
    cfg = cfg or BarrierConfig()
    best = np.inf
    for k, i in enumerate(world.cav_idx):
        sel = select_from_world(world, k, cfg, priority)
        sel.neighbours = [nb for nb in sel.neighbours if not nb.virtual]
        if world.crashed[i] or not sel.neighbours:
            continue
        best = min(best, float(sel.worst_values(world.state[i, :4], (0.0,) * 4).min()))
    return float(best)
