"""The QP layout: its blocks tile the variables and the rows, and the kernels read it."""

from __future__ import annotations

import numpy as np
import pytest

from safe_rmm.control.mpc_layout import (
    C,
    QpConstants,
    QpWeights,
    W,
    cbf_row,
    dyn_row,
    inp_row,
    pattern,
    qp_layout,
    ucol,
    xcol,
)
from safe_rmm.control.mpc_model import MpcConfig
from safe_rmm.sim.dynamics import VehicleConfig


@pytest.mark.parametrize(("n", "m"), [(1, 0), (1, 3), (10, 9), (7, 2)])
def test_blocks_tile_the_columns_and_the_rows(n, m):
    lay = qp_layout(n, m)
    cols = [xcol(k, i) for k in range(n + 1) for i in range(4)]
    cols += [ucol(lay, k, j) for k in range(n) for j in range(2)]
    cols += [first + k for first in (lay.ev, lay.ep, lay.sg) for k in range(n)]
    assert sorted(cols) == list(range(lay.nv)) and lay.nv == 9 * n + 4
    rows = list(range(4)) + [dyn_row(lay, k, i) for k in range(n) for i in range(4)]
    rows += [inp_row(lay, k, j) for k in range(n) for j in range(2)]
    single = (lay.rate, lay.v_min, lay.v_cap, lay.sg_min, lay.clf_v, lay.clf_psi, lay.heading)
    rows += [first + k for first in single for k in range(n)]
    rows += [cbf_row(lay, j, k) for j in range(m) for k in range(n)]
    assert sorted(rows) == list(range(lay.nr)) and lay.nr == 4 + 13 * n + m * n


def test_the_pattern_addresses_every_row_and_stays_inside_the_layout():
    lay = qp_layout(10, 9)
    a, p = pattern(10, 9)
    assert {r for r, _ in a} == set(range(lay.nr))
    assert all(0 <= c < lay.nv for _, c in a)
    assert all(r <= c < lay.nv for r, c in p)  # the upper triangle of P


def test_named_vectors_keep_their_field_order():
    assert tuple(W) == tuple(range(12)) and tuple(C) == tuple(range(7))
    vc, cfg = VehicleConfig(), MpcConfig()
    w = QpWeights.of(cfg, vc)
    assert w.accel == cfg.w_accel / vc.a_max**2 and w.vcap_lin == cfg.w_vcap_lin
    arr = np.array(w)
    assert arr[W.terminal] == cfg.w_terminal and arr[W.rate_psi] == cfg.clf_rate_psi
    cst = np.array(QpConstants(0.1, 2.0, 0.3, -6.0, 3.0, 0.5, -1.0))
    assert cst[C.gamma] == 0.3 and cst[C.heading_alpha] == -1.0
