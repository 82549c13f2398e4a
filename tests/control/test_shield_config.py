"""The CBF shield's parameters (control/shield_config.py): the robust shield's error bound is
the perception bound unless set, and the non-robust shield's is 0."""

from __future__ import annotations

from safe_rmm.control.shield_config import ShieldConfig
from safe_rmm.env.noise import NoiseConfig
from safe_rmm.robustness import PERCEPTION_BOUND

ROBUST = ShieldConfig(robust=True)


def test_default_error_bound_covers_the_evaluation_noise():
    noise = NoiseConfig()
    assert PERCEPTION_BOUND == noise.bound("err_v") >= noise.bound("rand")
    assert ROBUST.eps == PERCEPTION_BOUND and ShieldConfig().eps == 0.0


def test_a_set_error_bound_applies_to_the_robust_shield_only():
    assert ShieldConfig(robust=True, error_bound=2.0).eps == 2.0
    assert ShieldConfig(robust=False, error_bound=2.0).eps == 0.0
