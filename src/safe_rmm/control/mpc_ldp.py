"""The condensed QP of :mod:`~safe_rmm.control.mpc_condense` as a least-distance problem (LDP).

DAQP solves every QP ``min 0.5 w'Hw + f'w`` as the LDP ``min 0.5 |v|^2`` with ``H = L L'``
(Cholesky) and ``v = L'w + L^{-1} f``, so ``w = L^{-T} v - H^{-1} f``. A row
``bl <= a'w <= bu`` becomes ``bl + a'H^{-1}f <= (L^{-1} a)'v <= bu + a'H^{-1}f``: the same
optimum, and the same verdict (feasible or not), since the map is one to one. DAQP's own
set-up forms these rows densely, ``O(rows nw^2)`` for ``nw = 5N`` variables (about 100 us per
call here, most of a solve). This module forms them before DAQP is called, exploiting what the
MPC's QP is: ``H`` is block diagonal (a dense block for the inputs; each slack alone, since a
slack enters only its own cost term and its own row), so ``L^{-1}`` has that structure too and
each row costs about ``(2N)^2 / 2`` products.

Simple bounds: a variable whose column of ``L^{-1}`` has a single entry (a slack) keeps a
simple bound on its ``v`` (scaled by ``L_ii``); any other bounded variable (an input) becomes
a general row. DAQP then takes ``H = None``: the identity Hessian of the LDP.

Layout of :class:`Ldp` (``nw`` variables, ``g`` general rows): ``upper``/``lower``
(nw + g,): the simple bounds of ``v`` first (``+-INF`` where a variable has none), then the
general rows; ``rows`` (g, nw) the rows' coefficients in ``v``. The input bounds come first
among the general rows (the same ones every tick), then the kept rows of the condensed QP in
their order.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from safe_rmm.control.mpc_fill import INF


class Ldp(NamedTuple):
    """Work arrays of :func:`to_ldp` for ``nw`` variables and at most ``g_max`` general rows:
    ``linv`` (nw, nw) the inverse Cholesky factor, ``hf`` (nw,) ``H^{-1} f``, ``rows``
    (g_max, nw), ``upper``/``lower`` (nw + g_max,), ``span`` (nw,) one past the last nonzero
    row of each column of ``linv``."""

    linv: np.ndarray
    hf: np.ndarray
    rows: np.ndarray
    upper: np.ndarray
    lower: np.ndarray
    span: np.ndarray

    @staticmethod
    def alloc(nw: int, g_max: int) -> Ldp:
        return Ldp(
            np.zeros((nw, nw)),
            np.zeros(nw),
            np.zeros((g_max, nw)),
            np.zeros(nw + g_max),
            np.zeros(nw + g_max),
            np.zeros(nw, dtype=np.int64),
        )


@njit(cache=True)
def _cholesky(h, nb):
    """The lower Cholesky factor (nb, nb) of ``h[:nb, :nb]``, in plain loops: LAPACK's (through
    OpenBLAS) can differ in the last bit with the memory alignment of its input, which would
    make an episode depend on the process it runs in."""
    chol = np.zeros((nb, nb))
    for j in range(nb):
        s = h[j, j]
        for k in range(j):
            s -= chol[j, k] * chol[j, k]
        chol[j, j] = np.sqrt(s)
        for i in range(j + 1, nb):
            t = h[i, j]
            for k in range(j):
                t -= chol[i, k] * chol[j, k]
            chol[i, j] = t / chol[j, j]
    return chol


@njit(cache=True)
def inverse_factor(h, linv, span):
    """``linv = L^{-1}`` for ``h = L L'`` (lower triangular); ``span[c]`` one past the last
    nonzero row of column ``c`` of ``linv``.

    ``h`` is factorised as a dense leading block (every row and column with an off-diagonal
    entry: the inputs) and a diagonal rest (the slacks); zero entries of the block's factor
    are skipped."""
    n = h.shape[0]
    nb = 0
    for i in range(n):
        for j in range(i):
            if h[i, j] != 0.0 or h[j, i] != 0.0:
                nb = max(nb, i + 1)
    linv[:, :] = 0.0
    chol = _cholesky(h, nb)
    first = np.empty(nb, dtype=np.int64)  # first nonzero column of each row of the factor
    for i in range(nb):
        first[i] = i
        for k in range(i):
            if chol[i, k] != 0.0:
                first[i] = k
                break
    for j in range(nb):
        linv[j, j] = 1.0 / chol[j, j]
        span[j] = j + 1
        for i in range(j + 1, nb):
            s = 0.0
            for k in range(max(j, first[i]), i):
                s += chol[i, k] * linv[k, j]
            if s != 0.0:
                linv[i, j] = -s / chol[i, i]
                span[j] = i + 1
    for i in range(nb, n):
        linv[i, i] = 1.0 / np.sqrt(h[i, i])
        span[i] = i + 1


@njit(cache=True)
def _row(a, linv, span, out):
    """``out = L^{-1} a`` (the coefficients of a'w in v) for a row ``a`` (nw,)."""
    out[:] = 0.0
    for i in range(a.shape[0]):
        ai = a[i]
        if ai != 0.0:
            for k in range(i, span[i]):
                out[k] += ai * linv[k, i]


@njit(cache=True)
def _shifted(lo, hi, off, upper, lower, at):
    """Bounds ``[lo + off, hi + off]`` at ``at`` (an infinite side stays infinite)."""
    lower[at] = lo + off if lo > -INF / 2 else -INF
    upper[at] = hi + off if hi < INF / 2 else INF


@njit(cache=True)
def to_ldp(cond, kept, ldp):
    """Write :class:`Ldp` ``ldp`` from the :class:`~safe_rmm.control.mpc_condense.Condensed`
    ``cond`` with ``kept`` general rows; returns the number of general rows of the LDP."""
    h, f, xl, xu, ac, bl, bu = cond
    linv, hf, rows, upper, lower, span = ldp
    nw = h.shape[0]
    inverse_factor(h, linv, span)
    g = np.zeros(nw)  # L^{-1} f
    for k in range(nw):
        for i in range(k, span[k]):
            g[i] += linv[i, k] * f[k]
    for k in range(nw):  # H^{-1} f = L^{-T} L^{-1} f
        s = 0.0
        for i in range(k, span[k]):
            s += linv[i, k] * g[i]
        hf[k] = s
    n_rows = 0
    for i in range(nw):  # the simple bounds of w
        lower[i], upper[i] = -INF, INF
        if xl[i] <= -INF / 2 and xu[i] >= INF / 2:
            continue
        if span[i] == i + 1:  # a single entry: a simple bound of v_i
            d = linv[i, i]
            lower[i] = (xl[i] + hf[i]) / d if xl[i] > -INF / 2 else -INF
            upper[i] = (xu[i] + hf[i]) / d if xu[i] < INF / 2 else INF
            continue
        rows[n_rows, :] = 0.0
        for k in range(i, span[i]):
            rows[n_rows, k] = linv[k, i]
        _shifted(xl[i], xu[i], hf[i], upper, lower, nw + n_rows)
        n_rows += 1
    for r in range(kept):
        _row(ac[r], linv, span, rows[n_rows])
        off = 0.0
        for i in range(nw):
            off += ac[r, i] * hf[i]
        _shifted(bl[r], bu[r], off, upper, lower, nw + n_rows)
        n_rows += 1
    return n_rows


@njit(cache=True)
def from_ldp(v, linv, span, hf, w):
    """``w = L^{-T} v - H^{-1} f``: the condensed QP's variables of an LDP solution ``v``."""
    for k in range(w.shape[0]):
        s = -hf[k]
        for i in range(k, span[k]):
            s += linv[i, k] * v[i]
        w[k] = s
