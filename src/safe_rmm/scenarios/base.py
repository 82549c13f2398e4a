"""What a scenario hands to the environment: the road, the spawned world, the CAV goals."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from safe_rmm.config import ConfigError
from safe_rmm.sim.collision import overlap_matrix
from safe_rmm.sim.road import Road, lane_point


@dataclass(frozen=True)
class Signal:
    """A fixed signal phase: lane ids facing green and red, and their stop-line arc lengths."""

    green: tuple[int, ...] = ()
    red: tuple[int, ...] = ()
    stop_s: dict[int, float] = field(default_factory=dict)


@dataclass
class Spawn:
    """Initial conditions of one episode.

    Attributes:
        state: (n, 6) initial true states; CAVs first, then HDVs.
        kind: (n,) 0 CAV, 1 HDV.
        lane: (n,) lane of each vehicle.
        behaviour: (n_hdv,) HDV behaviour codes; v_des: (n_hdv,) desired speeds [m/s].
        dest_s: (n_cav,) arc length on the CAV's lane where its destination lies [m].
        start_s: (n_cav,) arc length at spawn [m].
        stop_go: the stop-and-go script, if any HDV has one.
        info: scenario-specific facts (e.g. which CAV each red-light runner targets).
    """

    state: np.ndarray
    kind: np.ndarray
    lane: np.ndarray
    behaviour: np.ndarray
    v_des: np.ndarray
    dest_s: np.ndarray
    start_s: np.ndarray
    stop_go: object = None
    info: dict = field(default_factory=dict)


def place(road: Road, lanes: list[int], s: list[float], v: list[float]) -> np.ndarray:
    """States (n, 6) of vehicles on the centres of ``lanes`` at arc lengths ``s``, speeds ``v``."""
    out = np.zeros((len(lanes), 6))
    for k, (ln, sk, vk) in enumerate(zip(lanes, s, v, strict=True)):
        x, y, h = lane_point(int(ln), float(sk), 0.0, road.pts, road.cum, road.offsets)
        out[k, 0], out[k, 1], out[k, 2], out[k, 3] = x, y, h, vk
    return out


def check_clear(
    state: np.ndarray, length: float, width: float, margin: float, lane_width: float = np.inf
) -> bool:
    """True when no two spawned bodies overlap once inflated by ``margin`` m at each end and by
    ``margin`` m in width. The width inflation is capped at half the free room between two
    vehicles side by side in adjacent lanes, ``(lane_width - width) / 2``, so that such
    neighbours are not rejected."""
    n = len(state)
    lateral = min(margin, max(lane_width - width, 0.0) / 2)
    hit = overlap_matrix(state, np.full(n, length + 2 * margin), np.full(n, width + lateral))
    return not hit.any()


def check_headway(
    group: list, s: list, v: list, length: float, margin: float, headway: float
) -> bool:
    """True when every follower on a shared path starts far enough behind its leader.

    ``group[k]`` names the path vehicle k starts on (vehicles with equal groups share it),
    ``s``, ``v`` their arc lengths [m] and speeds [m/s]. A follower must be at least
    ``length + margin + headway * v_follower`` behind its leader (centre to centre), so that no
    spawn starts already inside a time-headway conflict it may be unable to brake out of.
    """
    for g in set(group):
        ks = sorted((k for k in range(len(group)) if group[k] == g), key=lambda k: s[k])
        for rear, front in zip(ks[:-1], ks[1:], strict=True):
            if s[front] - s[rear] < length + margin + headway * v[rear]:
                return False
    return True


class SpawnError(ConfigError):
    """No initial condition of a scenario's config could be sampled (the message names the
    field to change)."""


def sample_until(
    fn, rng: np.random.Generator, tries: int, field_name: str, why: str, fallback=None
):
    """Call ``fn(rng)`` until it returns non-None; then, if given, ``fallback(rng)`` the same
    way (``tries`` times each); after that raise a :class:`SpawnError` naming ``field_name``.

    ``fallback`` only runs where ``fn`` failed ``tries`` times, so a config that ``fn`` spawns
    draws exactly the same episodes as without it.
    """
    for sampler in (fn, fallback) if fallback is not None else (fn,):
        for _ in range(tries):
            out = sampler(rng)
            if out is not None:
                return out
    raise SpawnError(f"{field_name}: cannot spawn without overlap after {tries} tries ({why})")


def place_one_by_one(draws: list, fits, rng: np.random.Generator, tries: int) -> list | None:
    """Vehicles placed one at a time: ``draws[k](rng)`` gives a candidate (lane, s, v, ...)
    for vehicle k, re-drawn up to ``tries`` times until ``fits(lanes, s, v)`` accepts it beside
    the vehicles already placed. Returns the candidates, or None when one never fits.

    Rejection of whole configurations needs luck for every vehicle at once; this needs it for
    one vehicle at a time, so dense settings (the caps) spawn too.
    """
    placed: list = []
    for draw in draws:
        for _ in range(tries):
            cand = draw(rng)
            trial = [*placed, cand]
            if fits([p[0] for p in trial], [p[1] for p in trial], [p[2] for p in trial]):
                placed.append(cand)
                break
        else:
            return None
    return placed


def arrival_time(distance: float, v0: float, a: float, v_max: float) -> float:
    """Time [s] to cover ``distance`` from speed ``v0`` at constant ``a`` up to ``v_max``."""
    if distance <= 0:
        return 0.0
    t_acc = max(v_max - v0, 0.0) / a
    d_acc = v0 * t_acc + 0.5 * a * t_acc**2
    if distance <= d_acc:
        return float((-v0 + np.sqrt(v0 * v0 + 2 * a * distance)) / a)
    return float(t_acc + (distance - d_acc) / v_max)
