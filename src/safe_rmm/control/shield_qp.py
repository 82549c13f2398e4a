"""The CBF shield's filter QP (:mod:`~safe_rmm.control.shield`): one barrier row as a record
(:class:`BarrierRow`) and the OSQP problem over (a, phi, one slack per row), set up once with a
fixed sparsity, only its data updated on each solve (:class:`FilterQp`)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import osqp
from scipy import sparse

from safe_rmm.control.shield_config import ShieldConfig
from safe_rmm.errors import SolveInterrupted


class BarrierRow(NamedTuple):
    """One barrier row of the filter QP: ``g_a a + g_phi phi + zeta >= rhs`` with the slack
    ``0 <= zeta <= zeta_max`` at cost ``rho`` (hard rows: ``zeta_max = slack_max``; soft ones:
    inf); ``h`` is the barrier value now, ``tag`` names the row (``front:j``, ``rear:j``,
    ``rear!:j`` on a lane being entered, ``first:j@lane``, ``yield:j@lane``)."""

    g_a: float
    g_phi: float
    rhs: float
    zeta_max: float
    rho: float
    h: float
    tag: str


NO_ROW = BarrierRow(0.0, 0.0, 0.0, 0.0, 0.0, np.inf, "")


class FilterQp:
    """The filter QP with ``m`` barrier rows, set up once; ``solve`` only updates its data.

    Variables (a, phi, zeta_1..m); rows: the input box, the m barriers, the m slack bounds. A
    slack costs rho (zeta + zeta^2 / 2): exact for rho above the multipliers (about |a| here),
    and far better conditioned for ADMM than MCP's 1e4 zeta with no quadratic term.
    """

    def __init__(self, m: int, cfg: ShieldConfig) -> None:
        self.m, n = m, 2 + m
        pat = np.zeros((2 + 2 * m, n))
        pat[0, 0] = pat[1, 1] = 1.0
        pat[2 : 2 + m, 2:] = pat[2 + m :, 2:] = np.eye(m)
        self.dense = pat.copy()  # barrier columns (a, phi) are overwritten on every solve
        pat[2 : 2 + m, :2] = 1.0
        a = sparse.csc_matrix(pat)
        self.rows = a.indices.copy()
        self.cols = np.repeat(np.arange(n), np.diff(a.indptr))
        self.w = np.r_[cfg.w_accel, cfg.w_steer]
        p = sparse.diags(np.r_[self.w, np.ones(m)]).tocsc()
        self.solver = osqp.OSQP()
        self.solver.setup(
            p,
            np.zeros(n),
            a,
            np.zeros(2 + 2 * m),
            np.ones(2 + 2 * m),
            verbose=False,
            eps_abs=1e-4,
            eps_rel=1e-4,
            max_iter=4000,
            polishing=True,
        )

    def solve(self, rows: list[BarrierRow], cmd, lo, hi) -> tuple[np.ndarray, bool, str]:
        """The filtered command: returns ((a, phi), ok, status); the first ``m`` rows are used."""
        m, k = self.m, min(len(rows), self.m)
        r = np.zeros((m, 5))
        r[:, 2] = -np.inf
        if k:
            r[:k] = [(w.g_a, w.g_phi, w.rhs, w.zeta_max, w.rho) for w in rows[:k]]
        self.dense[2 : 2 + m, :2] = r[:, :2]
        rho = np.where(np.isfinite(r[:, 2]), r[:, 4], 0.0)
        q, px = np.zeros(2 + m), np.empty(2 + m)
        q[:2], q[2:] = -self.w * np.asarray(cmd, float), rho
        px[:2], px[2:] = self.w, rho + 1e-6
        lo_b, up_b = np.zeros(2 + 2 * m), np.full(2 + 2 * m, np.inf)
        lo_b[:2], up_b[:2], lo_b[2 : 2 + m], up_b[2 + m :] = lo, hi, r[:, 2], r[:, 3]
        self.solver.update(q=q, Px=px, l=lo_b, u=up_b, Ax=self.dense[self.rows, self.cols])
        res = self.solver.solve(raise_error=False)
        if res.info.status_val == osqp.SolverStatus.OSQP_SIGINT:
            raise SolveInterrupted("OSQP: shield solve interrupted by SIGINT")
        ok = res.info.status_val == osqp.SolverStatus.OSQP_SOLVED
        return (np.asarray(res.x[:2]) if ok else np.asarray(cmd, float)), ok, res.info.status
