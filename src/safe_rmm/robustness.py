"""The perception bound eps: the one robustness section of the run config (``robustness``).

Every robust consumer assumes that each perceived component of another vehicle lies within eps of
its truth; the run config (:class:`safe_rmm.settings.Config`) gives each its bound from this
section, so that one ``--set robustness.epsilon=...`` changes all of them:

* the robust MPC-CBF's barrier: ``barrier.epsilon`` = ``epsilon`` (x, y, vx, vy);
* the robust shield: ``shield.error_bound`` = ``max(epsilon)`` (one bound [m, m/s]);
* the rule policy: ``rule.epsilon`` = ``max(x, y)`` [m], ``rule.epsilon_speed`` = ``max(vx, vy)``
  [m/s];
* the robust learner's perturbation bound: ``train.eps_max`` = ``max(epsilon)``.

The noise models (:mod:`safe_rmm.env.noise`) are not fed from it: they are the truth the bound is
an assumption about (a study may well set the bound below them, ``bench/robustness.py``);
``Config.noise_beyond_bound`` names the models that can exceed it, and
tests/test_perception_bound.py checks that at the defaults none does.

This module sits in the bottom layer so that every consumer's standalone default (and
``marl``, which may not import ``control``) reads the one constant.
"""

from __future__ import annotations

from pydantic import Field, field_validator

from safe_rmm.config import Frozen

PERCEPTION_BOUND = 5.5
"""Default bound eps [m, m/s] on each perceived component (x, y, vx, vy): the largest error of the
paper's noise models (``err_t`` / ``err_v``: ``|e0| <= 5`` plus a 0.5 jitter)."""


class RobustnessConfig(Frozen):
    """The perception error bound every robust consumer assumes (module doc)."""

    epsilon: tuple[float, float, float, float] = Field(
        (PERCEPTION_BOUND,) * 4,
        description="bound on |perceived - true| of another vehicle's (x, y [m], vx, vy [m/s]); "
        "a number sets all four",
    )

    @field_validator("epsilon", mode="before")
    @classmethod
    def _scalar(cls, v):
        return (v,) * 4 if isinstance(v, int | float) and not isinstance(v, bool) else v

    @field_validator("epsilon")
    @classmethod
    def _non_negative(cls, v: tuple[float, float, float, float]):
        if any(e < 0 for e in v):
            raise ValueError("epsilon must be non-negative")
        return v

    @property
    def position(self) -> float:
        """Bound on a perceived position component [m]: ``max(x, y)``."""
        return max(self.epsilon[:2])

    @property
    def speed(self) -> float:
        """Bound on a perceived velocity component [m/s]: ``max(vx, vy)``."""
        return max(self.epsilon[2:])

    @property
    def uniform(self) -> float:
        """One bound on every component [m, m/s] (the shield's, the learner's): ``max``."""
        return max(self.epsilon)
