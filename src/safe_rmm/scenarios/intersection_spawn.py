"""The intersection's spawn: CAVs on the green arms, red-light runners timed to meet them.

CAVs are drawn on the green arms (:func:`_draw_cav`: an approach lane offering one of
``cav_moves``, a distance from the stop line and a speed); each runner on a red arm is timed to
reach a conflict point with one of the CAVs near the time that CAV would (:func:`_draw_runner`);
:func:`spawn` keeps whole configurations without overlaps and with the follower headway. The
layout is :mod:`safe_rmm.scenarios.intersection`'s.
"""

from __future__ import annotations

import numpy as np

from safe_rmm.scenarios.base import (
    Spawn,
    arrival_time,
    check_clear,
    check_headway,
    place,
    place_one_by_one,
    sample_until,
)
from safe_rmm.scenarios.intersection import IntersectionConfig, lane_moves
from safe_rmm.sim.drivers import RUNNER
from safe_rmm.sim.road import Road


def _draw_cav(
    cfg: IntersectionConfig, road: Road, index: dict, usable: list[int], rng: np.random.Generator
) -> tuple[int, float, float, float]:
    """One CAV: (lane, start arc length [m], speed [m/s], destination arc length [m])."""
    arm = cfg.cav_arms[rng.integers(len(cfg.cav_arms))]
    # approach lanes offering one of cav_moves (all of them with the default moves)
    i = usable[rng.integers(len(usable))]
    moves = [m for m in lane_moves(cfg, i) if m in cfg.cav_moves]
    lane = index[(arm, i, moves[rng.integers(len(moves))])]
    s = cfg.arm_length - rng.uniform(*cfg.cav_spawn_range)
    v = rng.uniform(*cfg.cav_speed_range)
    return lane, s, v, road.lanes[lane].length - cfg.exit_length + cfg.destination_after_box


def _draw_runner(
    cfg: IntersectionConfig,
    road: Road,
    index: dict,
    h: int,
    lanes: list,
    s: list,
    v: list,
    rng: np.random.Generator,
    a_max: float,
    targeted: bool = True,
) -> tuple[int, float, float, int]:
    """Red-light runner ``h``: (lane, start s [m], speed [m/s], targeted CAV or -1), timed to
    reach a conflict point with one of the CAVs ``lanes[:n_cavs]`` near that CAV's arrival."""
    arm = cfg.hdv_arms[h % len(cfg.hdv_arms)]
    own = [index[(arm, i, "straight")] for i in range(cfg.lanes_per_direction)]
    pairs = (
        [
            (c, ln, sc, sh)
            for c in range(cfg.n_cavs)
            for ln in own
            for other, sc, sh in road.conflicts_of(lanes[c])
            if other == ln
        ]
        if targeted
        else []
    )
    vh = rng.uniform(*cfg.hdv_speed_range)
    if pairs:
        c, lane, sc, sh = pairs[rng.integers(len(pairs))]
        t_c = arrival_time(sc - s[c], v[c], a_max, cfg.speed_limit)
        t_h = t_c + rng.uniform(-cfg.conflict_jitter, cfg.conflict_jitter)
        return lane, float(np.clip(sh - vh * t_h, 0.0, cfg.arm_length - 2.0)), vh, c
    return own[rng.integers(len(own))], cfg.arm_length - rng.uniform(10.0, 60.0), vh, -1


def spawn(
    cfg: IntersectionConfig,
    road: Road,
    index: dict,
    rng: np.random.Generator,
    length: float,
    width: float,
    a_max: float,
) -> Spawn:
    """Sample one episode's initial conditions (no overlaps; runners timed to conflict).

    Whole configurations are drawn first (up to 200 tries: the paper's settings always spawn
    this way); dense settings that this rejection cannot fill fall back to
    :func:`~safe_rmm.scenarios.base.place_one_by_one` (each vehicle re-drawn until it fits
    beside those already placed; a runner that cannot be timed at a CAV fits untargeted).
    """
    approach = {lane: (arm, i) for (arm, i, _), lane in index.items()}
    usable = [
        i
        for i in range(cfg.lanes_per_direction)
        if any(m in cfg.cav_moves for m in lane_moves(cfg, i))
    ]

    def fits(lanes: list, s: list, v: list) -> bool:
        state = place(road, lanes, s, v)
        return check_clear(
            state, length, width, cfg.spawn_margin, cfg.lane_width
        ) and check_headway(
            [approach[ln] for ln in lanes], s, v, length, cfg.spawn_margin, cfg.spawn_headway
        )

    def build(lanes: list, s: list, v: list, dest: list, targets: list) -> Spawn:
        n_h = cfg.n_hdvs
        return Spawn(
            place(road, lanes, s, v),
            np.array([0] * cfg.n_cavs + [1] * n_h),
            np.array(lanes),
            np.full(n_h, RUNNER),
            np.array(v[cfg.n_cavs :]),
            np.array(dest),
            np.array(s[: cfg.n_cavs]),
            None,
            {"runner_targets": targets},
        )

    def attempt(rng: np.random.Generator) -> Spawn | None:
        cavs = [_draw_cav(cfg, road, index, usable, rng) for _ in range(cfg.n_cavs)]
        lanes, s, v, dest = (list(col) for col in zip(*cavs, strict=True))
        targets = []
        for h in range(cfg.n_hdvs):
            lane, sh, vh, c = _draw_runner(cfg, road, index, h, lanes, s, v, rng, a_max)
            lanes.append(lane)
            s.append(sh)
            v.append(vh)
            targets.append(c)
        return build(lanes, s, v, dest, targets) if fits(lanes, s, v) else None

    def one_by_one(rng: np.random.Generator) -> Spawn | None:
        draws = [lambda r, k=k: _draw_cav(cfg, road, index, usable, r) for k in range(cfg.n_cavs)]
        placed = place_one_by_one(draws, fits, rng, 50)
        if placed is None:
            return None
        lanes, s, v = ([p[m] for p in placed] for m in range(3))
        dest, targets = [p[3] for p in placed], []
        for h in range(cfg.n_hdvs):
            for k in range(100):  # timed at a CAV first, untargeted in the last half
                lane, sh, vh, c = _draw_runner(
                    cfg, road, index, h, lanes, s, v, rng, a_max, targeted=k < 50
                )
                if fits([*lanes, lane], [*s, sh], [*v, vh]):
                    break
            else:
                return None
            lanes.append(lane)
            s.append(sh)
            v.append(vh)
            targets.append(c)
        return build(lanes, s, v, dest, targets)

    return sample_until(
        attempt,
        rng,
        200,
        "scenario.n_cavs",
        "too many CAVs for the approach lanes and cav_spawn_range",
        fallback=one_by_one,
    )
