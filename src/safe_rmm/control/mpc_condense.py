"""The MPC's sparse-form QP condensed: the states eliminated, a QP in the inputs and slacks.

:func:`~safe_rmm.control.mpc_fill.fill` writes the sparse form (variables ``z = (X, w)``: states
X (4 (N + 1)), then ``w`` = inputs, CLF slacks and speed-cap slacks (5N), as laid out by
:mod:`~safe_rmm.control.mpc_layout`). Its first
4 (N + 1) rows (initial state, linearised dynamics) are equalities whose state block is unit
lower triangular (row r has a 1 on state r and otherwise only earlier states), so the states
are eliminated exactly: ``X = T w + t`` by forward substitution (:func:`condense`). The other
rows become dense rows in ``w`` (a row with no finite bound, an unused slot, is left out) and
the cost ``0.5 z' P z + q' z`` becomes ``0.5 w' H w + f' w`` (H includes the states' part and
the 1e-6 diagonal of every variable, so it is positive definite). Slack variables stay
variables, so the soft constraints (CLFs, speed cap) are soft exactly as in the sparse form;
the CBF and every other row stay hard. :func:`expand` maps a solution back to ``z`` and the
sparse form's rows. Both visit only the structural nonzeros (:class:`Sparsity`).
"""

from __future__ import annotations

from functools import cache
from typing import NamedTuple

import numpy as np
from numba import njit

from safe_rmm.control.mpc_fill import INF
from safe_rmm.control.mpc_layout import pattern, qp_layout


class Condensed(NamedTuple):
    """The condensed QP in ``w`` (nw = nv - nx): ``h`` (nw, nw), ``f`` (nw,), the simple bounds
    ``xl``/``xu`` (nw,) of ``w``, and the other kept rows ``ac`` (rows - nx, nw) with bounds
    ``bl``/``bu``."""

    h: np.ndarray
    f: np.ndarray
    xl: np.ndarray
    xu: np.ndarray
    ac: np.ndarray
    bl: np.ndarray
    bu: np.ndarray


class Sparsity(NamedTuple):
    """The structural nonzeros of the sparse form (:func:`~safe_rmm.control.mpc_layout.pattern`):
    row ``r`` of A has its columns ``a_col[a_ptr[r]:a_ptr[r + 1]]`` (ascending); P's stored
    triangle its entries (``p_row``, ``p_col``) in row-major order."""

    a_ptr: np.ndarray
    a_col: np.ndarray
    p_row: np.ndarray
    p_col: np.ndarray


@cache
def sparsity(n: int, m: int) -> Sparsity:
    """The :class:`Sparsity` of horizon ``n`` and ``m`` slots (built once per size)."""
    a_ent, p_ent = pattern(n, m)
    nr = qp_layout(n, m).nr
    a = sorted(set(a_ent))
    a_ptr = np.searchsorted(np.array([r for r, _ in a]), np.arange(nr + 1)).astype(np.int64)
    p = sorted(set(p_ent))
    return Sparsity(
        a_ptr,
        np.array([c for _, c in a], dtype=np.int64),
        np.array([r for r, _ in p], dtype=np.int64),
        np.array([c for _, c in p], dtype=np.int64),
    )


@njit(cache=True)
def condense(buf, sp, nx, out, rows, tm, t0):
    """Eliminate the states (the first ``nx`` rows and columns) of the sparse-form QP.

    ``buf`` is the :class:`~safe_rmm.control.mpc_layout.QpBuffers` as written by :func:`fill`,
    ``sp`` the :class:`Sparsity` of its size: only the structural nonzeros are visited, in the
    order a dense sweep meets them (so the sums are the same).
    Writes :class:`Condensed` ``out`` (the simple bounds from the rows with a single unit entry
    on one ``w``), the sparse-form index of each kept row into ``rows``, and ``X = T w + t``
    into ``tm`` (nx, nw) and ``t0`` (nx,); returns the number of kept rows.

    Only the first ``nu`` columns of ``w`` (the inputs) enter the dynamics, so the other
    columns of ``T`` are zero and are never formed; the cost's state block is used entry by
    entry (it is sparse: the lateral error's 2 x 2 per stage and the diagonal).
    """
    d_a, d_p, q, lo, hi = buf.d_a, buf.d_p, buf.q, buf.lo, buf.hi
    h, f, xl, xu, ac, bl, bu = out.h, out.f, out.xl, out.xu, out.ac, out.bl, out.bu
    nv = d_a.shape[1]
    nw, nr = nv - nx, d_a.shape[0]
    nu = 0  # the inputs: columns of w that the dynamics rows touch
    for r in range(nx):
        for c in range(nw - 1, nu - 1, -1):
            if d_a[r, nx + c] != 0.0:
                nu = c + 1
                break
    tm[:, :] = 0.0
    for r in range(nx):  # unit lower-triangular forward substitution: X_r = T_r w + t_r
        t0[r] = lo[r]
        for c in range(nu):
            tm[r, c] = -d_a[r, nx + c]
        for t in range(sp.a_ptr[r], sp.a_ptr[r + 1]):
            c = sp.a_col[t]
            if c >= r:
                break
            e = d_a[r, c]
            if e != 0.0:
                t0[r] -= e * t0[c]
                for cc in range(nu):
                    tm[r, cc] -= e * tm[c, cc]
    # z'Pz with X = T w + t: h = T'(Pxx T + Pxw) + Pxw'T + Pww, f = T'(Pxx t + qx) + Pxw't + qw
    pt = np.zeros((nx, nu))  # Pxx T
    y = q[:nx].copy()  # Pxx t + qx
    h[:, :] = 0.0
    f[:] = q[nx:]
    for t in range(sp.p_row.shape[0]):
        i, j = sp.p_row[t], sp.p_col[t]
        p = d_p[i, j]
        if p != 0.0:
            for side in range(2 if i != j else 1):  # P is symmetric, stored once
                a, b = (i, j) if side == 0 else (j, i)
                if a < nx and b < nx:
                    for c in range(nu):
                        pt[a, c] += p * tm[b, c]
                    y[a] += p * t0[b]
                elif a < nx:  # Pxw: in h twice (T'Pxw and its transpose), in f once
                    for c in range(nu):
                        h[c, b - nx] += p * tm[a, c]
                        h[b - nx, c] += p * tm[a, c]
                    f[b - nx] += p * t0[a]
                elif b >= nx:
                    h[a - nx, b - nx] += p
    for s in range(nx):
        for c in range(nu):
            e = tm[s, c]
            if e != 0.0:
                f[c] += e * y[s]
                for cc in range(nu):
                    h[c, cc] += e * pt[s, cc]
    xl[:] = -INF
    xu[:] = INF
    kept = 0
    for r in range(nx, nr):
        if lo[r] <= -INF / 2 and hi[r] >= INF / 2:
            continue
        n_x, n_w, col = 0, 0, -1
        for t in range(sp.a_ptr[r], sp.a_ptr[r + 1]):
            c = sp.a_col[t]
            if d_a[r, c] != 0.0:
                if c < nx:
                    n_x += 1
                else:
                    n_w, col = n_w + 1, c - nx
        if n_x == 0 and n_w == 1 and d_a[r, nx + col] == 1.0:  # a simple bound on w[col]
            xl[col], xu[col] = max(xl[col], lo[r]), min(xu[col], hi[r])
            continue
        off = 0.0
        for c in range(nw):
            ac[kept, c] = d_a[r, nx + c]
        for t in range(sp.a_ptr[r], sp.a_ptr[r + 1]):  # each row has a few state entries
            s = sp.a_col[t]
            if s >= nx:
                break
            e = d_a[r, s]
            if e != 0.0:
                off += e * t0[s]
                for c in range(nu):
                    ac[kept, c] += e * tm[s, c]
        bl[kept] = lo[r] - off if lo[r] > -INF / 2 else -INF
        bu[kept] = hi[r] - off if hi[r] < INF / 2 else INF
        rows[kept] = r
        kept += 1
    return kept


@njit(cache=True)
def expand(tm, t0, w, d_a, sp, z, az):
    """``z = (T w + t, w)`` and ``az = A z`` (the sparse-form rows over their structural
    nonzeros ``sp``, a :class:`Sparsity`), in plain loops (no BLAS: the same bits in every
    process)."""
    nx, nw = tm.shape
    for r in range(nx):
        s = t0[r]
        for c in range(nw):
            s += tm[r, c] * w[c]
        z[r] = s
    z[nx:] = w
    for r in range(d_a.shape[0]):
        s = 0.0
        for t in range(sp.a_ptr[r], sp.a_ptr[r + 1]):
            s += d_a[r, sp.a_col[t]] * z[sp.a_col[t]]
        az[r] = s
