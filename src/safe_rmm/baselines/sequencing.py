"""RULE's safe sequencing at one conflict point, worst case within the perception error bounds.

The ego's predicted profiles (:func:`ego_profiles`: arc length [m] and speed [m/s] over time [s]
under each throttle level) against each other vehicle at a conflict point (:class:`Conflict`):
the ego goes *first* when it clears the point before the earliest version of the other comes
within its headway, *second* when the latest version has cleared the point before the ego comes
within its own (:func:`slacks`); :func:`choose` takes the fastest profile that is safe against
every conflict. :func:`may_claim` is the CAV-CAV priority test (could the other CAV conclude that
it goes first?). The policy that builds the conflicts is :class:`~safe_rmm.baselines.rule.
RulePolicy`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from safe_rmm.baselines.rule_config import RuleConfig


@dataclass(frozen=True)
class Conflict:
    """Another vehicle at one conflict point, as the ego perceives it.

    ``s_point``: the point's arc length on the ego lane [m]; ``dist``: the other's distance to it
    along its lane [m] (negative: past it); ``speed``: its along-lane speed [m/s]; ``accel``: what
    it may accelerate at (0: an HDV) [m/s^2] up to ``v_max`` [m/s]; ``ego_may_lead``: False when
    the ego may only go second; ``eps_s`` [m], ``eps_v`` [m/s]: along-lane error bounds.
    """

    s_point: float
    dist: float
    speed: float
    accel: float = 0.0
    v_max: float = 15.0
    ego_may_lead: bool = True
    eps_s: float = 0.0
    eps_v: float = 0.0


def reach_time(dist: float, v: float, a: float, v_max: float) -> float:
    """Time [s] to cover ``dist`` [m] from speed ``v`` [m/s] accelerating at ``a`` >= 0 up to
    ``v_max`` (0 if ``dist`` <= 0, inf if never)."""
    if dist <= 0.0:
        return 0.0
    v = max(v, 0.0)
    if a <= 0.0 or v >= v_max:
        return dist / v if v > 0.0 else np.inf
    t_acc = (v_max - v) / a
    d_acc = v * t_acc + 0.5 * a * t_acc**2
    if dist <= d_acc:
        return (np.sqrt(v * v + 2.0 * a * dist) - v) / a
    return t_acc + (dist - d_acc) / v_max


def ego_profiles(
    s0: float,
    v0: float,
    a_refs,
    cap_s: np.ndarray,
    cap_v: np.ndarray,
    gain: float,
    a_min: float,
    a_max: float,
    horizon: float,
    dt: float,
):
    """Predicted (t (T+1,), s (m, T+1), v (m, T+1)) of the ego under each of ``a_refs`` (m,)
    [m/s^2]: ``a = clip(min(a_ref, gain (cap(s) - v)), a_min, a_max)`` with the speed cap
    ``cap_v`` [m/s] tabulated at arc lengths ``cap_s`` [m]."""
    a_refs = np.asarray(a_refs, dtype=float)
    n = int(round(horizon / dt))
    s, v = np.empty((len(a_refs), n + 1)), np.empty((len(a_refs), n + 1))
    s[:, 0], v[:, 0] = s0, v0
    for k in range(n):
        cap = np.interp(s[:, k], cap_s, cap_v)
        a = np.clip(np.minimum(a_refs, gain * (cap - v[:, k])), a_min, a_max)
        v[:, k + 1] = np.maximum(v[:, k] + a * dt, 0.0)
        s[:, k + 1] = s[:, k] + 0.5 * (v[:, k] + v[:, k + 1]) * dt
    return np.arange(n + 1) * dt, s, v


def first_time(t: np.ndarray, x: np.ndarray, target: float) -> np.ndarray:
    """(m,) first time [s] each row of ``x`` (m, T+1) reaches ``target`` (interpolated; inf if
    never within the horizon)."""
    hit = x >= target
    k = hit.argmax(axis=1)
    rows = np.arange(x.shape[0])
    out = np.full(x.shape[0], np.inf)
    ok = hit[rows, k]
    out[ok & (k == 0)] = t[0]
    m = ok & (k > 0)
    k0, r = k[m] - 1, rows[m]
    frac = (target - x[r, k0]) / np.maximum(x[r, k0 + 1] - x[r, k0], 1e-12)
    out[m] = t[k0] + frac * (t[k0 + 1] - t[k0])
    return out


def slacks(t, s, v, c: Conflict, cfg: RuleConfig, clear: float) -> tuple[np.ndarray, np.ndarray]:
    """(first, second) time slacks [s], each (m,), of the ego profiles against ``c``: the ego may
    go first where ``first >= 0`` and second where ``second >= 0``."""
    t_clear = first_time(t, s, c.s_point + clear)
    d_w, v_w = c.dist - c.eps_s, c.speed + c.eps_v  # the earliest other
    t_near = reach_time(
        d_w - clear - cfg.phi_s * v_w - cfg.delta_s, v_w, c.accel, max(c.v_max, v_w)
    )
    with np.errstate(invalid="ignore"):  # inf - inf: neither ever gets there
        first = np.nan_to_num(t_near - t_clear, nan=np.inf)
    if not c.ego_may_lead:
        first[:] = -np.inf
    t_gone = max(c.dist + c.eps_s + clear, 0.0) / max(c.speed - c.eps_v, cfg.v_floor)  # latest
    second = first_time(t, s + cfg.phi_s * v, c.s_point - clear - cfg.delta_s) - t_gone
    return first, second


def may_claim(
    c: Conflict,
    ego_dist: float,
    ego_v: float,
    a_max: float,
    v_max: float,
    cfg: RuleConfig,
    clear: float,
) -> bool:
    """Could CAV ``c`` (most favourable: closer, faster, at ``c.accel``) conclude that it goes
    first ahead of the ego, modelled as a CAV ``ego_dist`` [m] before the point at ``ego_v``?"""
    t_other = reach_time(c.dist - c.eps_s + clear, c.speed + c.eps_v, c.accel, c.v_max)
    head = clear + cfg.phi_s * ego_v + cfg.delta_s
    return t_other <= reach_time(ego_dist - head, ego_v, a_max, v_max)


def safe_rows(t, s, v, conflicts: list[Conflict], cfg: RuleConfig, clear: float) -> np.ndarray:
    """(m,) bool: profiles that go first or second safely against every conflict."""
    safe = np.ones(s.shape[0], dtype=bool)
    for c in conflicts:
        first, second = slacks(t, s, v, c, cfg, clear)
        safe &= (first >= 0.0) | (second >= 0.0)
    return safe


def choose(
    t, s, v, conflicts: list[Conflict], cfg: RuleConfig, clear: float, committed: bool
) -> int:
    """Row (rows ordered fastest first) of the fastest worst-case safe profile; else (with
    ``nominal_fallback``) of the fastest one free of overlap at the perceived states (no error
    shift, no headway); else the last (slowest) row, or row 0 when ``committed``."""
    safe = safe_rows(t, s, v, conflicts, cfg, clear)
    if not safe.any() and cfg.nominal_fallback:
        nominal = [replace(c, eps_s=0.0, eps_v=0.0) for c in conflicts]
        occupancy = cfg.model_copy(update={"phi_s": 0.0, "delta_s": 0.0})
        safe = safe_rows(t, s, v, nominal, occupancy, clear)
    if safe.any():
        return int(np.argmax(safe))
    return 0 if committed else s.shape[0] - 1
