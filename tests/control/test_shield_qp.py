"""The CBF shield's filter QP (control/shield_qp.py) on rows written by hand: no row returns
the command, a hard row moves it exactly onto its bound, a slack is taken only where its cost
is below the command's and never beyond its bound, an infeasible hard row fails and returns the
command, and rows past the QP's size are not used."""

from __future__ import annotations

import numpy as np
import pytest

from safe_rmm.control.shield_config import ShieldConfig
from safe_rmm.control.shield_qp import NO_ROW, BarrierRow, FilterQp

CFG = ShieldConfig()
LO, HI = [-5.886, -0.1], [3.924, 0.1]  # (a [m/s^2], phi [rad]) bounds


def _row(rhs: float, zeta_max: float = 0.0, rho: float = 100.0, g_a=1.0, g_phi=0.0):
    """``g_a a + g_phi phi + zeta >= rhs``."""
    return BarrierRow(g_a, g_phi, rhs, zeta_max, rho, 0.0, "test")


def _solve(rows, cmd=(0.0, 0.02), m: int = 4):
    return FilterQp(m, CFG).solve(rows, np.array(cmd), LO, HI)


def test_no_row_returns_the_command():
    u, ok, status = _solve([])
    assert ok and status == "solved" and np.allclose(u, (0.0, 0.02), atol=1e-4)


def test_a_hard_row_moves_the_command_onto_its_bound():
    u, ok, _ = _solve([_row(1.5)])
    assert ok and u[0] == pytest.approx(1.5, abs=2e-3) and u[1] == pytest.approx(0.02, abs=1e-3)
    u, ok, _ = _solve([_row(-1.0)])  # already holds: untouched
    assert ok and np.allclose(u, (0.0, 0.02), atol=1e-3)
    u, ok, _ = _solve([_row(0.05, g_a=0.0, g_phi=1.0)])  # a steering row
    assert ok and u[1] == pytest.approx(0.05, abs=1e-3) and abs(u[0]) < 1e-3


def test_a_slack_is_used_only_where_it_is_cheap_and_within_its_bound():
    u, ok, _ = _solve([_row(1.5, zeta_max=0.5, rho=100.0)])  # dear slack: none used
    assert ok and u[0] == pytest.approx(1.5, abs=2e-3)
    u, ok, _ = _solve([_row(1.5, zeta_max=0.5, rho=0.1)])  # cheap slack: up to its bound
    assert ok and u[0] == pytest.approx(1.0, abs=2e-3)
    # soft row (no bound): (1.5 - z) = 0.1 (1 + z) at the optimum, z = 1.4 / 1.1
    u, ok, _ = _solve([_row(1.5, zeta_max=np.inf, rho=0.1)])
    assert ok and u[0] == pytest.approx(1.5 - 1.4 / 1.1, abs=2e-3)


def test_an_infeasible_hard_row_fails_and_returns_the_command():
    u, ok, status = _solve([_row(10.0)])  # a >= 10 beyond a_max
    assert not ok and "infeasible" in status and np.array_equal(u, (0.0, 0.02))


def test_rows_past_the_qp_size_are_not_used():
    rows = [_row(0.5), _row(1.0), _row(10.0)]
    u, ok, _ = _solve(rows, m=2)
    assert ok and u[0] == pytest.approx(1.0, abs=2e-3)
    assert not _solve(rows, m=3)[1]  # the negative control: with room for it, it fails


def test_the_row_record():
    row = _row(1.5, zeta_max=0.5)
    assert row._fields == ("g_a", "g_phi", "rhs", "zeta_max", "rho", "h", "tag")
    assert NO_ROW.h == np.inf and NO_ROW.tag == ""
