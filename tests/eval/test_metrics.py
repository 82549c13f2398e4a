"""The true-barrier metric (eval.metrics) on small worlds with a closed form."""

from __future__ import annotations

import numpy as np
import pytest

from safe_rmm.control.barrier_config import BarrierConfig
from safe_rmm.eval.metrics import true_min_barrier
from tests.control.conftest import ClosedLoop, highway_road

CFG = BarrierConfig()


def test_true_min_barrier_on_a_world():
    loop = ClosedLoop(highway_road(), (1, 20.0, 10.0), [(1, 40.0, 8.0, "idm")])
    b = true_min_barrier(loop.world)
    expect = 20.0**2 / (CFG.preceding.a * (10.0 + CFG.preceding.v0)) ** 2 - 1.0
    assert b == pytest.approx(expect, rel=1e-6)
    loop = ClosedLoop(highway_road(), (1, 20.0, 10.0), [(0, 40.0, 8.0, "idm")])
    assert true_min_barrier(loop.world) == np.inf  # other lane: not constrained
