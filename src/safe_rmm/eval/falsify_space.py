"""The search space of falsification: a point of the unit cube -> one episode's initial state.

An episode seed fixes the discrete structure (which lane each vehicle spawns on, which CAV each
red-light runner is timed at, which HDV does the stop-and-go) and the noise and controller
streams; a point ``u`` in ``[0, 1]^d`` sets the continuous parameters, each mapped linearly onto
the scenario's documented range:

* intersection: per CAV its distance to the stop line (``cav_spawn_range``) and speed
  (``cav_speed_range``); per runner its speed (``hdv_speed_range``) and arrival offset at its
  conflict point (``+-conflict_jitter``), the start position following as in the scenario;
* highway: per vehicle its start arc length (``cav_spawn_range`` / ``hdv_spawn_range``) and speed
  (``cav_speed_range`` / ``hdv_speed_range``); the stop-and-go braking onset
  (``stop_go_time_range``) and hold (``stop_go_hold_range``).

A decoded state must pass the scenario's own spawn checks (no overlap with ``spawn_margin``, the
intersection's headway); :func:`decode` returns None otherwise.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from safe_rmm.scenarios.base import Spawn, arrival_time, check_clear, check_headway, place


def _lin(u: float, rng: tuple[float, float]) -> float:
    return float(rng[0] + float(np.clip(u, 0.0, 1.0)) * (rng[1] - rng[0]))


def dimension(cfg) -> int:
    """Number of continuous parameters of scenario config ``cfg``."""
    n = 2 * cfg.n_cavs + 2 * cfg.n_hdvs
    return n + (2 if cfg.name == "highway" and cfg.stop_go else 0)


def decode(cfg, layout, base: Spawn, u: np.ndarray, vehicle) -> Spawn | None:
    """The spawn of point ``u`` (:func:`dimension`,) on the structure of ``base``."""
    if cfg.name != "highway":  # the intersection and the scenarios built on its spawn
        return _intersection(cfg, layout, base, u, vehicle)
    return _highway(cfg, layout, base, u, vehicle)


def _intersection(cfg, layout, base: Spawn, u, vehicle) -> Spawn | None:
    road, n_c = layout.road, cfg.n_cavs
    lanes = [int(x) for x in base.lane]
    s = [cfg.arm_length - _lin(u[2 * c], cfg.cav_spawn_range) for c in range(n_c)]
    v = [_lin(u[2 * c + 1], cfg.cav_speed_range) for c in range(n_c)]
    for h, target in enumerate(base.info["runner_targets"]):
        uh = u[2 * n_c + 2 * h : 2 * n_c + 2 * h + 2]
        vh = _lin(uh[0], cfg.hdv_speed_range)
        lane = lanes[n_c + h]
        points = (
            [(sc, sh) for other, sc, sh in road.conflicts_of(lanes[target]) if other == lane]
            if target >= 0
            else []
        )
        if points:
            sc, sh = points[0]
            t_c = arrival_time(sc - s[target], v[target], vehicle.a_max, cfg.speed_limit)
            t_h = t_c + _lin(uh[1], (-cfg.conflict_jitter, cfg.conflict_jitter))
            sh0 = float(np.clip(sh - vh * t_h, 0.0, cfg.arm_length - 2.0))
        else:
            sh0 = cfg.arm_length - _lin(uh[1], (10.0, 60.0))
        s.append(sh0)
        v.append(vh)
    approach = {lane: (arm, i) for (arm, i, _), lane in layout.index.items()}
    state = place(road, lanes, s, v)
    if not (
        check_clear(state, vehicle.length, vehicle.width, cfg.spawn_margin, cfg.lane_width)
        and check_headway(
            [approach[ln] for ln in lanes],
            s,
            v,
            vehicle.length,
            cfg.spawn_margin,
            cfg.spawn_headway,
        )
    ):
        return None
    return replace(base, state=state, v_des=np.array(v[n_c:]), start_s=np.array(s[:n_c]))


def _highway(cfg, layout, base: Spawn, u, vehicle) -> Spawn | None:
    off, n_c, n = 50.0, cfg.n_cavs, cfg.n_cavs + cfg.n_hdvs
    s = [
        off + _lin(u[2 * k], cfg.cav_spawn_range if k < n_c else cfg.hdv_spawn_range)
        for k in range(n)
    ]
    v = [
        _lin(u[2 * k + 1], cfg.cav_speed_range if k < n_c else cfg.hdv_speed_range)
        for k in range(n)
    ]
    lanes = [int(x) for x in base.lane]
    state = place(layout.road, lanes, s, v)
    if not check_clear(state, vehicle.length, vehicle.width, cfg.spawn_margin, cfg.lane_width):
        return None
    stop_go = base.stop_go
    if cfg.stop_go:
        stop_go = replace(
            stop_go,
            t_brake=_lin(u[2 * n], cfg.stop_go_time_range),
            hold=_lin(u[2 * n + 1], cfg.stop_go_hold_range),
        )
    return replace(
        base, state=state, v_des=np.array(v[n_c:]), start_s=np.array(s[:n_c]), stop_go=stop_go
    )


def describe(cfg, sp: Spawn) -> dict:
    """The decoded parameters of spawn ``sp``, in physical units, for a case file."""
    out = {
        "lane": [int(x) for x in sp.lane],
        "x": sp.state[:, 0].round(4).tolist(),
        "y": sp.state[:, 1].round(4).tolist(),
        "speed": sp.state[:, 3].round(4).tolist(),
    }
    if sp.stop_go is not None:
        out["stop_go"] = {
            "t_brake": round(sp.stop_go.t_brake, 4),
            "hold": round(sp.stop_go.hold, 4),
            "decel": sp.stop_go.decel,
        }
    if "runner_targets" in sp.info:
        out["runner_targets"] = [int(t) for t in sp.info["runner_targets"]]
    return out


class FixedSpawn:
    """A scenario stand-in whose ``spawn`` returns one prepared :class:`Spawn` (the layout
    stays the scenario's): ``env.scenario = FixedSpawn(sp)`` before ``env.reset``."""

    def __init__(self, spawn: Spawn) -> None:
        self.sp = spawn

    def spawn(self, cfg, layout, rng, vehicle) -> Spawn:
        return self.sp
