"""The constraint slots of one CAV's MPC problem and their worst-case barrier along a plan.

Each of the ``m`` slots (:func:`slot_count`) holds one neighbour's frame intervals (m, N + 1, 4)
[m] at the stage times and its ellipse parameters (a, b [m], v0 [m/s], fixed_scale, mode), or,
in the last slot, the stopping-distance barrier whose wall [m] is :func:`stop_wall`; an unused
slot holds a far-away box. :func:`cbf_values` evaluates every slot's worst-case barrier
(:mod:`~safe_rmm.control.barrier`) and its gradient along predicted states.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from safe_rmm.control.barrier import stop_barrier, worst_barrier
from safe_rmm.control.barrier_config import LANE_FRONT, PRECEDING, STOP, BarrierConfig
from safe_rmm.control.neighbours import Selection


@njit(cache=True)
def cbf_values(xs, cth, sth, iv, par):
    """Worst-case barrier (m, N + 1) and its gradient (m, N + 1, 4) along states ``xs``.

    ``iv`` (m, N + 1, 4) frame intervals, ``par`` (m, 5) = (a, b, v0, fixed_scale, mode); a
    ``STOP`` slot (the stopping-distance barrier) reads its wall from ``iv[j, k, 0]`` and
    ``par[j, :3]`` = (tau, beta, scale).
    """
    m, n1 = iv.shape[0], xs.shape[0]
    val, grad = np.zeros((m, n1)), np.zeros((m, n1, 4))
    for j in range(m):
        for k in range(n1):
            rl = cth * xs[k, 0] + sth * xs[k, 1]
            rt = -sth * xs[k, 0] + cth * xs[k, 1]
            if int(par[j, 4]) == STOP:
                b, gl, gv = stop_barrier(rl, xs[k, 3], iv[j, k, 0], par[j, 0], par[j, 1], par[j, 2])
                val[j, k] = b
                grad[j, k, 0], grad[j, k, 1], grad[j, k, 3] = cth * gl, sth * gl, gv
                continue
            b, gl, gt, gv = worst_barrier(
                rl,
                rt,
                xs[k, 3],
                iv[j, k, 0],
                iv[j, k, 1],
                iv[j, k, 2],
                iv[j, k, 3],
                par[j, 0],
                par[j, 1],
                par[j, 2],
                par[j, 3],
                int(par[j, 4]),
            )
            val[j, k] = b
            grad[j, k, 0] = cth * gl - sth * gt
            grad[j, k, 1] = sth * gl + cth * gt
            grad[j, k, 3] = gv
    return val, grad


@njit(cache=True)
def fill_slots(iv_nb, par_nb, cases, m, n1, mode, stop_par, dt, decel):
    """Intervals (m, n1, 4), ellipse parameters (m, 5) and the in-use flags (m,) of the slots.

    The first ``len(iv_nb)`` slots hold the neighbours (``iv_nb`` their intervals, ``par_nb``
    (k, 4) their (a, b, v0, fixed_scale), ``cases`` (k,)); unused slots a far-away box. With
    ``stop_par`` (5,) = (tau, beta, d0, -1, STOP) (empty: no stopping barrier) the last slot
    holds the stopping barrier when there is a wall (:func:`stop_wall`).
    """
    iv = np.empty((m, n1, 4))
    par = np.empty((m, 5))
    active = np.zeros(m, dtype=np.bool_)
    for j in range(m):
        for k in range(n1):
            iv[j, k, 0], iv[j, k, 1] = 1e3 - 1.0, 1e3
            iv[j, k, 2], iv[j, k, 3] = 1e3 - 1.0, 1e3
        par[j, 0], par[j, 1], par[j, 2], par[j, 3], par[j, 4] = 1.0, 1.0, 1.0, -1.0, mode
    k_nb = iv_nb.shape[0]
    if k_nb == 0:
        return iv, par, active
    iv[:k_nb] = iv_nb
    for j in range(k_nb):
        par[j, :4] = par_nb[j]
        active[j] = True
    if stop_par.shape[0]:
        wall = _stop_wall(iv_nb, cases, dt, decel, stop_par[2])
        if np.isfinite(wall):
            iv[m - 1, :, 0] = wall
            par[m - 1] = stop_par
            active[m - 1] = True
    return iv, par, active


def slot_count(bcfg: BarrierConfig) -> int:
    """Constraint slots of one CAV's problem: the neighbours, plus one stopping barrier."""
    return bcfg.max_neighbours + int(bcfg.stopping)


def stop_wall(sel: Selection, iv: np.ndarray, dt: float, decel: float, d0: float) -> float:
    """The stopping barrier's wall ``W`` [m] in the frame (:mod:`~safe_rmm.control.barrier`).

    The nearest worst-case stopping point of the vehicles ahead on the ego's way (case i,
    the front of case ii, virtual stops), minus ``d0``; ``inf`` when there is none. ``iv`` are
    their frame intervals at stage times ``k dt``, so the lowest frame speed is
    ``(iv[j, 1, 0] - iv[j, 0, 0]) / dt``; ``decel`` is the other vehicles' hardest braking.
    """
    cases = np.array([nb.case for nb in sel.neighbours[: len(iv)]], dtype=np.int64)
    return _stop_wall(np.asarray(iv, dtype=float), cases, float(dt), float(decel), float(d0))


@njit(cache=True)
def _stop_wall(iv, cases, dt, decel, d0):
    wall = np.inf
    for j in range(min(iv.shape[0], cases.shape[0])):
        if cases[j] == PRECEDING or cases[j] == LANE_FRONT:
            u = (iv[j, 1, 0] - iv[j, 0, 0]) / dt
            u = 0.0 if 0.0 > u else u  # max(u, 0.0)
            x = iv[j, 0, 0] + u * u / (2.0 * decel) - d0
            wall = x if x < wall else wall  # min(wall, x)
    return wall
