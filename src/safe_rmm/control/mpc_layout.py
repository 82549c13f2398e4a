"""Where each variable and each row of the MPC-CBF's QP sits, and its named parameter vectors.

Variables ``z`` (nv = 9N + 4), in blocks: states X_0..X_N (4 each: x, y relative to the ego's
position at the tick, psi, v), inputs U_0..U_{N-1} (a, phi), speed-CLF slacks e_v (N),
heading-CLF slacks e_psi (N), speed-cap slacks sigma (N).

Rows (nr = 4 + 13N + mN), in blocks: initial state (4); linearised dynamics (4 per stage);
input bounds (a, phi per stage); steering rate; v_{k+1} >= 0; v_{k+1} - sigma_k <= v_ref;
sigma_k >= 0; speed CLF; heading CLF; heading bound on psi_{k+1} (one each per stage); the
DT-CBF of each neighbour slot (N per slot, slot-major).

:func:`qp_layout` is the one place these offsets are written. The sparsity pattern
(:func:`pattern`) and the values (:func:`~safe_rmm.control.mpc_fill.fill`) both address the QP
through it and the index helpers below, which numba compiles into the kernels (a layout built
inside a kernel costs nothing at the call).

:class:`QpWeights` and :class:`QpConstants` name the entries of the two parameter vectors the
kernels read; a kernel reads them as ``w[W.accel]``, ``cst[C.dt]`` (``W``, ``C`` are the field
positions, a global tuple numba folds to constants), so the call passes plain arrays.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from safe_rmm.sim.dynamics import VehicleConfig

N_STATE, N_INPUT = 4, 2
"""Entries of one stage's state X_k (x, y, psi, v) and input U_k (a, phi)."""


class QpLayout(NamedTuple):
    """First column of each variable block and first row of each row block (horizon ``n``,
    ``m`` slots); ``nv``, ``nr`` the totals. States X_k start at column 0."""

    n: int
    m: int
    u: int  # U_k[j] at u + 2 k + j
    ev: int  # e_v,k at ev + k
    ep: int  # e_psi,k at ep + k
    sg: int  # sigma_k at sg + k
    nv: int
    dyn: int  # X_{k+1}[i] - A X_k - B U_k = c: dyn + 4 k + i (rows 0..3: X_0 = x0)
    inp: int  # bounds of a_k, phi_k: inp + 2 k + j
    rate: int  # phi_k - phi_{k-1}: rate + k
    v_min: int  # v_{k+1} >= 0
    v_cap: int  # v_{k+1} - sigma_k <= v_ref
    sg_min: int  # sigma_k >= 0
    clf_v: int  # speed CLF
    clf_psi: int  # heading CLF
    heading: int  # heading bound on psi_{k+1}
    cbf: int  # slot j, stage k: cbf + j n + k
    nr: int


@njit(cache=True)
def qp_layout(n, m):
    """The :class:`QpLayout` of horizon ``n`` and ``m`` slots."""
    u = N_STATE * (n + 1)
    ev = u + N_INPUT * n
    ep, sg, nv = ev + n, ev + 2 * n, ev + 3 * n
    dyn = N_STATE
    inp = dyn + N_STATE * n
    rate = inp + N_INPUT * n
    v_min = rate + n
    v_cap, sg_min, clf_v = v_min + n, v_min + 2 * n, v_min + 3 * n
    clf_psi, heading, cbf = v_min + 4 * n, v_min + 5 * n, v_min + 6 * n
    return QpLayout(
        n, m, u, ev, ep, sg, nv, dyn, inp, rate, v_min, v_cap, sg_min, clf_v, clf_psi, heading,
        cbf, cbf + m * n,
    )  # fmt: skip


@njit(cache=True)
def xcol(k, i):
    """Column of X_k[i] (i = 0..3: x, y, psi, v)."""
    return N_STATE * k + i


@njit(cache=True)
def ucol(lay, k, j):
    """Column of U_k[j] (j = 0: a, 1: phi)."""
    return lay.u + N_INPUT * k + j


@njit(cache=True)
def dyn_row(lay, k, i):
    """Row of stage ``k``'s dynamics for X_{k+1}[i]."""
    return lay.dyn + N_STATE * k + i


@njit(cache=True)
def inp_row(lay, k, j):
    """Row of the bound on U_k[j]."""
    return lay.inp + N_INPUT * k + j


@njit(cache=True)
def cbf_row(lay, j, k):
    """Row of slot ``j``'s DT-CBF between stages ``k`` and ``k + 1``."""
    return lay.cbf + j * lay.n + k


def sizes(n: int, m: int) -> tuple[int, int]:
    """(variables, rows) for horizon ``n`` and ``m`` neighbour slots."""
    lay = qp_layout(n, m)
    return lay.nv, lay.nr


# Which states of X_k each dynamics row X_{k+1}[i] reads (the Jacobian A's structure), and
# which inputs (B's): x and y read psi and v, psi reads v, v only itself.
_DYN_STATES = ((0, 2, 3), (1, 2, 3), (2, 3), (3,))
_DYN_INPUTS = ((0, 1), (0, 1), (0, 1), (0,))


def pattern(n: int, m: int) -> tuple[list, list]:
    """Structural nonzeros (row, col) of A and of the upper triangle of P."""
    lay = qp_layout(n, m)
    a = [(i, xcol(0, i)) for i in range(N_STATE)]
    for k in range(n):
        for i in range(N_STATE):
            r = dyn_row(lay, k, i)
            a += [(r, xcol(k + 1, i))] + [(r, xcol(k, c)) for c in _DYN_STATES[i]]
            a += [(r, ucol(lay, k, j)) for j in _DYN_INPUTS[i]]
        a += [(inp_row(lay, k, j), ucol(lay, k, j)) for j in range(N_INPUT)]
        a += [(lay.rate + k, ucol(lay, k, 1))] + (
            [(lay.rate + k, ucol(lay, k - 1, 1))] if k else []
        )
        a += [(lay.v_min + k, xcol(k + 1, 3))]
        a += [(lay.v_cap + k, xcol(k + 1, 3)), (lay.v_cap + k, lay.sg + k)]
        a += [(lay.sg_min + k, lay.sg + k)]
        a += [(lay.clf_v + k, c) for c in (xcol(k, 3), ucol(lay, k, 0), lay.ev + k)]
        a += [(lay.clf_psi + k, xcol(k, c)) for c in (2, 3)]
        a += [(lay.clf_psi + k, ucol(lay, k, 1)), (lay.clf_psi + k, lay.ep + k)]
        a += [(lay.heading + k, xcol(k + 1, 2))]
        for j in range(m):
            r = cbf_row(lay, j, k)
            a += [(r, xcol(k + 1, c)) for c in (0, 1, 3)] + [(r, xcol(k, c)) for c in (0, 1, 3)]
    p = [(i, i) for i in range(lay.nv)]
    p += [(xcol(k, 0), xcol(k, 1)) for k in range(1, n + 1)]  # the lateral error's x-y term
    p += [(ucol(lay, k - 1, j), ucol(lay, k, j)) for k in range(1, n) for j in range(N_INPUT)]
    return a, p


class QpWeights(NamedTuple):
    """The cost's weights on the QP's own quantities (:meth:`of` normalises the config's)."""

    accel: float  # (a - a_ref)^2
    steer: float  # phi^2
    daccel: float  # (a_k - a_{k-1})^2
    dsteer: float  # (phi_k - phi_{k-1})^2
    lat: float  # (lateral error)^2
    terminal: float  # multiplier of the last stage's lat
    clf_v: float  # e_v^2
    clf_psi: float  # e_psi^2
    rate_v: float  # speed CLF rate eta_v [1/s]
    rate_psi: float  # heading CLF rate eta_psi [1/s]
    vcap: float  # sigma^2
    vcap_lin: float  # sigma

    @classmethod
    def of(cls, cfg, vehicle: VehicleConfig) -> QpWeights:
        """The weights of an :class:`~safe_rmm.control.mpc_model.MpcConfig` for ``vehicle``."""
        return cls(
            cfg.w_accel / vehicle.a_max**2,
            cfg.w_steer / vehicle.steer_max**2,
            cfg.w_daccel / vehicle.a_max**2,
            cfg.w_dsteer / vehicle.steer_max**2,
            cfg.w_lat / cfg.lat_scale**2,
            cfg.w_terminal,
            cfg.w_clf_v / cfg.clf_v_scale**2,
            cfg.w_clf_psi / cfg.clf_psi_scale**2,
            cfg.clf_rate_v,
            cfg.clf_rate_psi,
            cfg.w_vcap,
            cfg.w_vcap_lin,
        )


class QpConstants(NamedTuple):
    """The constants of one controller's QP."""

    dt: float  # stage length [s]
    wheelbase: float  # [m]
    gamma: float  # DT-CBF rate
    a_min: float  # [m/s^2]
    a_max: float  # [m/s^2]
    steer_rate: float  # |phi_k - phi_{k-1}| <= steer_rate dt [rad/s]
    heading_alpha: float  # heading bound [rad], or -1: none


W = QpWeights(*range(len(QpWeights._fields)))
"""Position of each weight in the array a kernel reads (``w[W.accel]``)."""
C = QpConstants(*range(len(QpConstants._fields)))
"""Position of each constant in the array a kernel reads (``cst[C.dt]``)."""


class QpBuffers(NamedTuple):
    """The dense QP a kernel writes: ``d_a`` (nr, nv), ``d_p`` (nv, nv) upper triangle,
    ``q`` (nv,), row bounds ``lo``, ``hi`` (nr,)."""

    d_a: np.ndarray
    d_p: np.ndarray
    q: np.ndarray
    lo: np.ndarray
    hi: np.ndarray


class QpData(NamedTuple):
    """One tick's problem as a kernel reads it (the arrays of
    :class:`~safe_rmm.control.mpc_model.ProblemData`, same names and shapes)."""

    x0: np.ndarray
    u_cur: np.ndarray
    ubar: np.ndarray
    xbar: np.ndarray
    refs: np.ndarray
    vref: np.ndarray
    aref: np.ndarray
    vcap: float
    phimax: np.ndarray
    iv: np.ndarray
    par: np.ndarray
    active: np.ndarray
    cth: float
    sth: float
    shift: np.ndarray
