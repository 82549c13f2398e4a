"""Multi-lane straight highway with a stop-and-go HDV (paper Sec. V).

Lanes run along +x; lane 0 is the rightmost (y = 0), lane i lies at y = i * lane_width, so a
lane's left neighbour is i + 1. CAVs spawn behind the HDVs; HDVs keep their lanes at random speeds
in ``hdv_speed_range`` under IDM, and one random HDV brakes hard to near standstill and then
re-accelerates. CAVs aim for the speed limit and a destination ``destination`` metres ahead.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field, model_validator

from safe_rmm.config import Frozen
from safe_rmm.scenarios.base import Spawn, check_clear, place, place_one_by_one, sample_until
from safe_rmm.sim.drivers import IDM, STOP_GO, StopGo
from safe_rmm.sim.road import Lane, Road


class HighwayConfig(Frozen):
    """Parameters of the highway scenario (lengths in m, speeds in m/s, times in s)."""

    name: Literal["highway"] = "highway"
    n_lanes: int = Field(
        4,
        ge=1,
        le=6,
        description="lanes: one more than the HDVs, so that a "
        "lane is free at the start and lane choice matters (SPEC: >= 3)",
    )
    lane_width: float = Field(3.75, ge=2.5, le=5.0)
    length: float = Field(600.0, ge=100.0, description="road length [m]")
    n_cavs: int = Field(3, ge=1, le=8)
    n_hdvs: int = Field(3, ge=0, le=10)
    cav_spawn_range: tuple[float, float] = Field((5.0, 25.0), description="CAV start s [m]")
    hdv_spawn_range: tuple[float, float] = Field((45.0, 80.0), description="HDV start s [m]")
    cav_speed_range: tuple[float, float] = (8.0, 11.0)
    hdv_speed_range: tuple[float, float] = (7.0, 9.0)
    speed_limit: float = Field(20.0, gt=0)
    destination: float = Field(220.0, gt=0, description="goal arc length for the CAVs [m]")
    episode_time: float = Field(15.0, gt=0)
    stop_go: bool = Field(True, description="one random HDV performs a stop-and-go")
    stop_go_time_range: tuple[float, float] = Field((2.0, 6.0), description="braking onset [s]")
    stop_go_decel: float = Field(
        5.886,
        gt=0,
        description="hard-braking deceleration [m/s^2]; "
        "at most -vehicle.a_min (it was 6.0, which the truth model "
        "clipped to 5.886: same episodes)",
    )
    stop_go_min_speed: float = Field(0.5, ge=0, description="near-standstill speed [m/s]")
    stop_go_hold_range: tuple[float, float] = Field((1.0, 2.5), description="hold duration [s]")
    stop_go_reaccel: float = Field(2.0, gt=0, description="re-acceleration (IDM a_max) [m/s^2]")
    spawn_margin: float = Field(2.0, ge=0, description="clearance between spawned bodies [m]")

    @model_validator(mode="after")
    def _check(self) -> HighwayConfig:
        for name in (
            "cav_spawn_range",
            "hdv_spawn_range",
            "cav_speed_range",
            "hdv_speed_range",
            "stop_go_time_range",
            "stop_go_hold_range",
        ):
            lo, hi = getattr(self, name)
            if not 0 <= lo <= hi:
                raise ValueError(f"{name} must satisfy 0 <= low <= high, got {(lo, hi)}")
        if self.hdv_spawn_range[1] >= self.length or self.destination >= self.length:
            raise ValueError("hdv_spawn_range and destination must lie within length")
        if max(self.cav_speed_range[1], self.hdv_speed_range[1]) > self.speed_limit:
            raise ValueError("cav_speed_range and hdv_speed_range must not exceed speed_limit")
        if self.stop_go and self.n_hdvs == 0:
            raise ValueError("stop_go needs n_hdvs >= 1")
        return self


def build_road(cfg: HighwayConfig) -> Road:
    """``n_lanes`` straight parallel lanes; lane changes allowed everywhere."""
    lanes = []
    for i in range(cfg.n_lanes):
        y = i * cfg.lane_width
        pts = np.array([[-50.0, y], [cfg.length, y]])
        left = i + 1 if i + 1 < cfg.n_lanes else -1
        right = i - 1
        lanes.append(
            Lane(
                i, pts, cfg.lane_width, cfg.speed_limit, left, right, (0.0, cfg.length), f"lane{i}"
            )
        )
    return Road(tuple(lanes))


def _lanes_for(n: int, n_lanes: int, rng: np.random.Generator) -> list[int]:
    """Distinct lanes while there are enough, then random ones."""
    order = list(rng.permutation(n_lanes))
    return [int(order[k]) if k < n_lanes else int(rng.integers(n_lanes)) for k in range(n)]


def spawn(
    cfg: HighwayConfig, road: Road, rng: np.random.Generator, length: float, width: float
) -> Spawn:
    """Sample one episode: CAVs behind HDVs, one stop-and-go HDV, no overlaps.

    Whole configurations are drawn first (up to 200 tries: the paper's settings always spawn
    this way); dense settings fall back to placing one vehicle at a time
    (:func:`~safe_rmm.scenarios.base.place_one_by_one`).
    """
    off = 50.0  # lanes start at x = -50 so that s = x + 50

    def fits(lanes: list, s: list, v: list) -> bool:
        return check_clear(
            place(road, lanes, s, v), length, width, cfg.spawn_margin, cfg.lane_width
        )

    def build(
        cav_l: list, hdv_l: list, s: list, v: list, v_hdv: list, rng: np.random.Generator
    ) -> Spawn:
        behaviour = np.full(cfg.n_hdvs, IDM)
        stop_go = None
        if cfg.stop_go:
            k = int(rng.integers(cfg.n_hdvs))
            behaviour[k] = STOP_GO
            stop_go = StopGo(
                float(rng.uniform(*cfg.stop_go_time_range)),
                cfg.stop_go_decel,
                cfg.stop_go_min_speed,
                float(rng.uniform(*cfg.stop_go_hold_range)),
                cfg.stop_go_reaccel,
            )
        n = cfg.n_cavs
        return Spawn(
            place(road, cav_l + hdv_l, s, v + v_hdv),
            np.array([0] * n + [1] * cfg.n_hdvs),
            np.array(cav_l + hdv_l),
            behaviour,
            np.array(v_hdv),
            np.full(n, off + cfg.destination),
            np.array(s[:n]),
            stop_go,
            {},
        )

    def attempt(rng: np.random.Generator) -> Spawn | None:
        cav_l = _lanes_for(cfg.n_cavs, cfg.n_lanes, rng)
        hdv_l = _lanes_for(cfg.n_hdvs, cfg.n_lanes, rng)
        s = [off + rng.uniform(*cfg.cav_spawn_range) for _ in cav_l]
        s += [off + rng.uniform(*cfg.hdv_spawn_range) for _ in hdv_l]
        v = [rng.uniform(*cfg.cav_speed_range) for _ in cav_l]
        v_hdv = [rng.uniform(*cfg.hdv_speed_range) for _ in hdv_l]
        if not fits(cav_l + hdv_l, s, v + v_hdv):
            return None
        return build(cav_l, hdv_l, s, v, v_hdv, rng)

    def draw(lane: int, s_range: tuple, v_range: tuple):
        """A candidate on ``lane`` (-1: a random lane) in the given ranges."""

        def fn(r: np.random.Generator) -> tuple[int, float, float]:
            ln = int(r.integers(cfg.n_lanes)) if lane < 0 else lane
            return ln, off + r.uniform(*s_range), r.uniform(*v_range)

        return fn

    def one_by_one(rng: np.random.Generator) -> Spawn | None:
        cav_l = _lanes_for(cfg.n_cavs, cfg.n_lanes, rng)
        hdv_l = _lanes_for(cfg.n_hdvs, cfg.n_lanes, rng)
        draws = [
            draw(ln if k < cfg.n_lanes else -1, cfg.cav_spawn_range, cfg.cav_speed_range)
            for k, ln in enumerate(cav_l)
        ]
        draws += [
            draw(ln if k < cfg.n_lanes else -1, cfg.hdv_spawn_range, cfg.hdv_speed_range)
            for k, ln in enumerate(hdv_l)
        ]
        placed = place_one_by_one(draws, fits, rng, 50)
        if placed is None:
            return None
        n = cfg.n_cavs
        lanes, s, v = ([p[m] for p in placed] for m in range(3))
        return build(lanes[:n], lanes[n:], s, v[:n], v[n:], rng)

    return sample_until(
        attempt,
        rng,
        200,
        "scenario.n_cavs",
        "too many vehicles for n_lanes and the spawn ranges",
        fallback=one_by_one,
    )
