"""Signalised four-way multi-lane intersection with red-light runners (paper Sec. V).

Geometry (right-hand traffic, centre at the origin): four arms S, E, N, W, each with
``lanes_per_direction`` lanes each way of width ``lane_width``; the box spans
``|x|, |y| <= half_box = lanes * width + box_margin``. Each movement (approach lane + straight
line or circular turn + exit lane) is one lane: lane 0 (innermost) goes straight or left, the
outermost lane straight or right, the middle ones straight. CAVs approach on the green S/N arms
toward preset destinations; two HDVs on the red E/W arms run the light at about 10 m/s, timed to
reach a conflict point with a CAV near the time that CAV would (so a CAV that ignores them
collides in a good share of episodes).

This module is the scenario's configuration and layout (the road of all movements, the signal
phase); one episode's initial conditions are drawn by
:mod:`safe_rmm.scenarios.intersection_spawn`.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field, model_validator

from safe_rmm.config import Frozen
from safe_rmm.scenarios.base import Signal
from safe_rmm.sim.road import Lane, Road, find_conflicts

ARMS = ("S", "E", "N", "W")
MOVES = ("straight", "left", "right")


class IntersectionConfig(Frozen):
    """Parameters of the intersection scenario (lengths in m, speeds in m/s, times in s)."""

    name: Literal["intersection"] = "intersection"
    lanes_per_direction: int = Field(2, ge=1, le=4)
    lane_width: float = Field(3.5, ge=2.5, le=5.0)
    box_margin: float = Field(5.0, ge=2.0, description="box half-size beyond the lanes [m]")
    arm_length: float = Field(80.0, ge=20.0, description="approach length to the stop line [m]")
    exit_length: float = Field(50.0, ge=15.0, description="exit length after the box [m]")
    n_cavs: int = Field(3, ge=1, le=8)
    n_hdvs: int = Field(2, ge=0, le=6)
    cav_arms: tuple[str, ...] = Field(("S", "N"), description="arms the CAVs come from")
    hdv_arms: tuple[str, ...] = Field(("E", "W"), description="arms of the red-light runners")
    cav_moves: tuple[str, ...] = Field(MOVES, description="movements CAVs may be given")
    cav_speed_range: tuple[float, float] = (6.0, 9.0)
    cav_spawn_range: tuple[float, float] = Field(
        (12.0, 40.0), description="distance of a CAV from its stop line at spawn [m]"
    )
    hdv_speed_range: tuple[float, float] = Field((9.5, 10.5), description="runner speeds [m/s]")
    conflict_jitter: float = Field(
        1.5, ge=0, description="runner arrival at its conflict point minus the CAV's [s], +-"
    )
    speed_limit: float = Field(15.0, gt=0)
    destination_after_box: float = Field(20.0, ge=0, description="goal past the box exit [m]")
    episode_time: float = Field(12.0, gt=0)
    spawn_margin: float = Field(1.0, ge=0, description="clearance between spawned bodies [m]")
    spawn_headway: float = Field(
        1.0,
        ge=0,
        description="a follower on the same approach lane starts at least this "
        "time x its speed behind its leader, on top of the body and the margin [s]",
    )

    @model_validator(mode="after")
    def _check(self) -> IntersectionConfig:
        for name in ("cav_speed_range", "cav_spawn_range", "hdv_speed_range"):
            lo, hi = getattr(self, name)
            if not 0 <= lo <= hi:
                raise ValueError(f"{name} must satisfy 0 <= low <= high, got {(lo, hi)}")
        for name in ("cav_arms", "hdv_arms"):
            bad = [a for a in getattr(self, name) if a not in ARMS]
            if bad or not getattr(self, name):
                raise ValueError(f"{name} must be a non-empty subset of {ARMS}, got {bad}")
        if not self.cav_moves or any(m not in MOVES for m in self.cav_moves):
            raise ValueError(f"cav_moves must be a non-empty subset of {MOVES}")
        if self.cav_spawn_range[1] > self.arm_length - 5:
            raise ValueError("cav_spawn_range exceeds arm_length - 5 m")
        if self.cav_speed_range[1] > self.speed_limit:
            raise ValueError("cav_speed_range exceeds speed_limit")
        if self.destination_after_box > self.exit_length - 5:
            raise ValueError("destination_after_box must be at most exit_length - 5 m")
        return self

    @property
    def half_box(self) -> float:
        return self.lanes_per_direction * self.lane_width + self.box_margin


def _rot(points: np.ndarray, k: int) -> np.ndarray:
    c, s = np.cos(k * np.pi / 2), np.sin(k * np.pi / 2)
    return points @ np.array([[c, s], [-s, c]])


def _arc(centre: np.ndarray, radius: float, a0: float, a1: float, step: float = 1.0) -> np.ndarray:
    n = max(4, int(np.ceil(abs(a1 - a0) * radius / step)))
    a = np.linspace(a0, a1, n + 1)
    return centre + radius * np.stack([np.cos(a), np.sin(a)], axis=1)


def _movement(cfg: IntersectionConfig, i: int, move: str) -> np.ndarray:
    """Centre line, in the frame of the S arm (driving +y), of lane ``i``'s movement."""
    h, off = cfg.half_box, cfg.lane_width * (i + 0.5)
    start = np.array([[off, -(h + cfg.arm_length)], [off, -h]])
    if move == "straight":
        return np.vstack([start, [[off, h], [off, h + cfg.exit_length]]])
    if move == "left":
        arc = _arc(np.array([-h, -h]), h + off, 0.0, np.pi / 2)
        return np.vstack([start, arc[1:], [[-(h + cfg.exit_length), off]]])
    r = h - off
    arc = _arc(np.array([h, -h]), r, np.pi, np.pi / 2)
    return np.vstack([start, arc[1:], [[h + cfg.exit_length, -off]]])


def lane_moves(cfg: IntersectionConfig, i: int) -> tuple[str, ...]:
    """Movements allowed from approach lane ``i`` (0 innermost)."""
    n = cfg.lanes_per_direction
    moves = ["straight"]
    if i == 0:
        moves.append("left")
    if i == n - 1:
        moves.append("right")
    return tuple(moves)


def build_road(cfg: IntersectionConfig) -> tuple[Road, dict[tuple[str, int, str], int]]:
    """All movements of all arms as lanes, with conflict points; and the (arm, lane, move) index."""
    index, specs = {}, []
    for k, arm in enumerate(ARMS):
        for i in range(cfg.lanes_per_direction):
            for move in lane_moves(cfg, i):
                index[(arm, i, move)] = len(specs)
                specs.append((arm, i, move, _rot(_movement(cfg, i, move), k)))
    lanes = []
    for lid, (arm, i, move, pts) in enumerate(specs):
        left = index.get((arm, i - 1, "straight"), -1) if move == "straight" else -1
        right = index.get((arm, i + 1, "straight"), -1) if move == "straight" else -1
        lanes.append(
            Lane(
                lid,
                pts,
                cfg.lane_width,
                cfg.speed_limit,
                left,
                right,
                (0.0, cfg.arm_length - 5.0),
                f"{arm}{i}-{move}",
            )
        )
    lanes = tuple(lanes)
    return Road(lanes, find_conflicts(lanes)), index


def signal(cfg: IntersectionConfig, index: dict) -> Signal:
    """CAV arms face green, runner arms red; the stop line is at ``arm_length`` on every lane."""
    green = tuple(v for (arm, _, _), v in index.items() if arm not in cfg.hdv_arms)
    red = tuple(v for (arm, _, _), v in index.items() if arm in cfg.hdv_arms)
    return Signal(green, red, {v: cfg.arm_length for v in index.values()})
