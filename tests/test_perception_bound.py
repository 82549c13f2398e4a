"""The perception bound eps is written once (``control.barrier.PERCEPTION_BOUND``): every
consumer's default is it, and every noise model's error lies within it."""

from __future__ import annotations

from safe_rmm.baselines.rule import RuleConfig
from safe_rmm.control.barrier import PERCEPTION_BOUND, BarrierConfig
from safe_rmm.control.shield import ShieldConfig
from safe_rmm.env.noise import NOISES, NoiseConfig
from safe_rmm.marl.config import TrainConfig


def test_every_noise_model_lies_within_the_bound():
    cfg = NoiseConfig()
    bounds = {name: cfg.bound(name) for name in NOISES}
    assert all(b <= PERCEPTION_BOUND for b in bounds.values()), bounds
    assert max(bounds.values()) == PERCEPTION_BOUND  # tight: the bound of err_t / err_v


def test_every_consumer_defaults_to_the_bound():
    assert BarrierConfig().epsilon == (PERCEPTION_BOUND,) * 4
    assert ShieldConfig(robust=True).eps == PERCEPTION_BOUND and ShieldConfig().eps == 0.0
    rule = RuleConfig()
    assert rule.epsilon == rule.epsilon_speed == PERCEPTION_BOUND
    # marl may not import control, so the learner's bound is a literal tied here
    assert TrainConfig().eps_max == PERCEPTION_BOUND
