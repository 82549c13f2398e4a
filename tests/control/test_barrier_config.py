"""The barrier's config (:mod:`safe_rmm.control.barrier_config`): the default bound, the coverage
of the bodies and its validator, the cases and the derived settings."""

from __future__ import annotations

import numpy as np
import pytest

from safe_rmm.control.barrier_config import (
    CROSSING,
    LANE_FRONT,
    LANE_REAR,
    LIPSCHITZ,
    PRECEDING,
    VERTEX,
    BarrierConfig,
    CaseParams,
)
from safe_rmm.env.noise import NoiseConfig
from safe_rmm.sim.dynamics import BODY_LENGTH, BODY_WIDTH

CFG = BarrierConfig()


def test_default_epsilon_covers_evaluation_noise():
    nc = NoiseConfig()
    assert min(CFG.epsilon) >= max(nc.bound(n) for n in ("rand", "err_t", "err_v")) == 5.5


def test_validator_rejects_ellipse_smaller_than_bodies():
    with pytest.raises(ValueError, match="does not cover"):
        BarrierConfig(preceding=CaseParams(a=0.5, b=0.5, v0=1.0))


def test_coverage_of_aligned_bodies_is_the_box_of_two_bodies():
    """Both headings 0: the box is one body length by one body width (X = l, Y = w)."""
    case = CaseParams(a=1.0, b=1.0, v0=10.0, ego_heading_max=0.0, other_heading_max=0.0)
    want = (BODY_LENGTH / 10.0) ** 2 + (BODY_WIDTH / 10.0) ** 2
    assert case.coverage() == pytest.approx(want, rel=1e-12)


def test_coverage_grows_with_the_heading_allowed_up_to_the_diagonal():
    """A wider heading allowed only enlarges the box; at 90 degrees it is the diagonal's."""
    c = [CaseParams(a=1.0, b=1.0, v0=10.0, other_heading_max=h).coverage() for h in (0.0, 0.4, 1.0)]
    assert c[0] < c[1] < c[2]
    diag = np.hypot(BODY_LENGTH, BODY_WIDTH) / 2
    full = CaseParams(a=1.0, b=1.0, v0=10.0, ego_heading_max=np.pi / 2, other_heading_max=np.pi / 2)
    assert full.coverage() == pytest.approx(2 * (2 * diag / 10.0) ** 2, rel=1e-12)


def test_every_default_case_covers_and_the_cases_map_to_their_ellipses():
    assert all(CFG.case(k).coverage(CFG.length, CFG.width) < 1.0 for k in range(4))
    assert CFG.case(PRECEDING) is CFG.preceding and CFG.case(CROSSING) is CFG.crossing
    assert CFG.case(LANE_FRONT) is CFG.lane_change is CFG.case(LANE_REAR)


def test_epsilon_scalar_is_broadcast_and_negative_is_rejected():
    assert BarrierConfig(epsilon=0.5).epsilon == (0.5,) * 4
    with pytest.raises(ValueError, match="non-negative"):
        BarrierConfig(epsilon=(0.1, -0.1, 0.1, 0.1))


def test_derived_settings():
    assert CFG.mode == VERTEX and BarrierConfig(robust="lipschitz").mode == LIPSCHITZ
    wide = BarrierConfig(clearance=2.0)
    assert wide.zone_clear - CFG.zone_clear == pytest.approx(1.0)
    assert CFG.zone_clear == pytest.approx(0.5 * (CFG.length + CFG.width) + CFG.clearance)
    tight = BarrierConfig(crossing=CaseParams(a=1.4, b=1.2, v0=5.0, ego_heading_max=0.2))
    assert CFG.ego_heading_max == pytest.approx(0.4) and tight.ego_heading_max == pytest.approx(0.2)
