"""The CBF shield's barrier rows (control/shield_rows.py) against MCP's closed forms, one lane of
the highway, the CAV (world index 0) exactly on its lane: the front row ``h = gap - SD(v, v_f)``
with its gradient and right-hand side, the rear row soft on the own lane, and the robust
variant's worst vertex (the front vehicle ``eps`` closer and ``eps`` slower)."""

from __future__ import annotations

import pytest

from safe_rmm.control.shield import CbfShield
from safe_rmm.control.shield_config import ShieldConfig
from safe_rmm.robustness import PERCEPTION_BOUND
from tests.control.test_shield import hard_brake_env, scene_of

CFG = ShieldConfig()


def _sd(v_back: float, v_front: float, b: float, d0: float) -> float:
    return CFG.tau * v_back + CFG.kappa * (v_back**2 - v_front**2) / (2 * b) + d0


def _rows(edits, cfg=CFG):
    env = hard_brake_env()
    scene = scene_of(env, edits)
    rows = CbfShield(cfg).rows(scene, 0, int(scene.ego_lane[0]))
    return env, scene, {r.tag: r for r in rows}


@pytest.mark.parametrize(("v", "v_f"), [(12.0, 10.0), (8.0, 14.0)])
def test_the_front_row_is_mccs_safe_distance_barrier(v, v_f):
    env, scene, rows = _rows({0: {"s": 60.0, "v": v}, 1: {"s": 85.0, "v": v_f}})
    assert set(rows) == {"front:1"}
    row, b = rows["front:1"], -env.cfg.vehicle.a_min
    gap = 25.0 - 0.5 * (scene.length[0] + scene.length[1])
    h = gap - _sd(v, v_f, b, CFG.d0)
    assert row.h == pytest.approx(h, abs=1e-6)
    # dh/dt = v_f - v - (tau + kappa v / b) a (lead_accel 0, no steering term on the lane)
    assert row.g_a == pytest.approx(-(CFG.tau + CFG.kappa * v / b))
    assert row.g_phi == pytest.approx(0.0, abs=1e-9)
    assert row.rhs == pytest.approx(-((v_f - v) + CFG.eta * h), abs=1e-6)
    assert (row.zeta_max, row.rho) == (CFG.slack_max, CFG.slack_weight)  # hard


def test_the_rear_row_on_the_own_lane_is_soft():
    env, scene, rows = _rows({0: {"s": 60.0, "v": 10.0}, 1: {"s": 35.0, "v": 14.0}})
    assert set(rows) == {"rear:1"}
    row, b = rows["rear:1"], -env.cfg.vehicle.a_min
    gap = 25.0 - 0.5 * (scene.length[0] + scene.length[1])
    assert row.h == pytest.approx(gap - _sd(14.0, 10.0, b, CFG.d0), abs=1e-6)
    assert row.g_a == pytest.approx(CFG.kappa * 10.0 / b)  # braking lowers it: dh/dt falls
    assert row.zeta_max == float("inf") and row.rho == CFG.soft_weight


def test_the_robust_front_row_takes_the_worst_vertex():
    edits = {0: {"s": 60.0, "v": 12.0}, 1: {"s": 85.0, "v": 10.0}}
    env, scene, nominal = _rows(edits)
    _, _, robust = _rows(edits, ShieldConfig(robust=True))
    eps, b = PERCEPTION_BOUND, -env.cfg.vehicle.a_min
    gap = 25.0 - eps - 0.5 * (scene.length[0] + scene.length[1])
    h = gap - _sd(12.0, 10.0 - eps, b, CFG.d0)
    assert robust["front:1"].h == pytest.approx(h, abs=1e-6)
    assert robust["front:1"].h < nominal["front:1"].h - eps  # the negative control


def test_a_vehicle_beyond_the_horizon_gives_no_row():
    _, _, rows = _rows({0: {"s": 60.0, "v": 12.0}, 1: {"s": 60.0 + CFG.horizon + 5.0}})
    assert rows == {}
