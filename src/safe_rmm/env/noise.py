"""State-uncertainty models (paper Sec. III-B and V): perceived = true + error, others only.

Every model returns, per control tick, an error array of shape (n_cav, n, 4): the error on
(x, y, vx, vy) of every vehicle as perceived by every CAV; the CAV's own row is always zero (the
ego is exact). Models (paper values are the defaults):

* ``none``: no error.
* ``rand``: every tick, every (observer, vehicle, component): U(-3, 3).
* ``err_t``: during a window [t0, t0 + T) of the episode, every other vehicle carries
  e ~ U(e0 - 1/2, e0 + 1/2) per component, e0 = +-|e0|, |e0| ~ U(4, 5), sign random, fixed per
  episode; the same error whoever observes it.
* ``err_v``: a random subset V of the vehicles, drawn per episode, is observed by everyone with
  such an error for the whole episode.
* ``adv_ctrl`` (adversarial, policy-independent): every observer sees every other vehicle at the
  vertex of the box ``+-adv_bound`` around its true state that most relaxes the robust
  controller's constraints: the position farthest from the observer (error
  ``adv_bound * sign(p_j - p_i)`` per axis, which maximises the Euclidean distance over the
  box) and a velocity error of the same signs (it seems to move away). With ``adv_bound`` equal
  to the controller's ``barrier.epsilon`` the true state sits on the edge of the box the
  controller guards against: a direct test of the robust guarantee. It reads the true state of
  the world it is bound to (:meth:`NoiseModel.bind`).
* ``adv_policy`` (adversarial, against the high-level policy): at each decision, every CAV sees
  the other vehicles at the point of the box ``+-adv_policy_bound`` that moves the policy's
  action distribution farthest (KL) from the clean one, held over the decision period's control
  ticks; the search is :mod:`safe_rmm.env.policy_attack`'s and needs a probe of the policy
  (:class:`~safe_rmm.env.policy_attack.Probe`, set by whoever builds the policy:
  :meth:`AdvPolicy.set_probe`); without one the episode refuses to start.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field, model_validator

from safe_rmm.config import Frozen
from safe_rmm.env.policy_attack import (
    Attack,
    NoProbeError,
    Probe,
    Search,
    View,
    attack_policy,
)
from safe_rmm.robustness import PERCEPTION_BOUND

# Fields added after runs were saved: a run's identity (eval.training) leaves each out while it
# has its default, so that the runs saved before it existed keep theirs.
LATER_FIELDS = (
    "adv_policy_bound",
    "adv_policy_vertices",
    "adv_policy_sweeps",
    "adv_policy_masks",
)


class NoiseConfig(Frozen):
    """Magnitudes of the uncertainty models; components are (x [m], y [m], vx, vy [m/s])."""

    rand_bound: tuple[float, float, float, float] = Field((3.0, 3.0, 3.0, 3.0))
    target_magnitude: tuple[float, float] = Field((4.0, 5.0), description="|e0| range")
    target_jitter: float = Field(0.5, ge=0, description="half-width of the jitter around e0")
    err_t_start: tuple[float, float] = Field((2.5, 4.0), description="window start range [s]")
    err_t_duration: float = Field(5.0, gt=0, description="window length T [s]")
    err_v_fraction: float = Field(0.5, gt=0, le=1, description="share of vehicles in V")
    adv_bound: float = Field(
        PERCEPTION_BOUND,
        ge=0,
        description="adv_ctrl's error per "
        "component [m, m/s] (default: the perception bound, safe_rmm.robustness; not "
        "tied to robustness.epsilon, which it may exceed to test a too small bound)",
    )

    adv_policy_bound: float = Field(
        PERCEPTION_BOUND,
        ge=0,
        description="adv_policy's box half-width per component [m, m/s] (default: the "
        "perception bound)",
    )
    adv_policy_vertices: int = Field(
        8, ge=0, description="adv_policy: random box vertices tried per decision"
    )
    adv_policy_sweeps: int = Field(
        1,
        ge=0,
        description="adv_policy: refinement passes per decision (per-vehicle box vertices, "
        "then per-component moves)",
    )
    adv_policy_masks: Literal["exact", "clean"] = Field(
        "exact",
        description="adv_policy: the action masks its candidates are scored with: 'exact' "
        "(each candidate's own, the controller's recomputed per candidate) or 'clean' "
        "(those of the error-free percept, computed once per decision: about 2x faster "
        "over the robust MPC; the policy is still handed the chosen error's own masks)",
    )

    @model_validator(mode="after")
    def _check(self) -> NoiseConfig:
        if any(b < 0 for b in self.rand_bound):
            raise ValueError("rand_bound must be non-negative")
        lo, hi = self.target_magnitude
        if not 0 <= lo <= hi:
            raise ValueError("target_magnitude must satisfy 0 <= low <= high")
        if not 0 <= self.err_t_start[0] <= self.err_t_start[1]:
            raise ValueError("err_t_start must satisfy 0 <= low <= high")
        return self

    def bound(self, name: str) -> float:
        """The largest |error| [m or m/s] model ``name`` can produce (its infinity-norm bound)."""
        return max(self.bounds(name))

    def bounds(self, name: str) -> tuple[float, float, float, float]:
        """The largest |error| model ``name`` can produce on each of (x, y [m], vx, vy [m/s])."""
        if name == "none":
            return (0.0,) * 4
        if name == "rand":
            return self.rand_bound
        if name == "adv_ctrl":
            return (self.adv_bound,) * 4
        if name == "adv_policy":
            return (self.adv_policy_bound,) * 4
        return (self.target_magnitude[1] + self.target_jitter,) * 4


class NoiseModel:
    """Base: no error."""

    name = "none"

    def __init__(self, cfg: NoiseConfig) -> None:
        self.cfg = cfg

    def reset(self, rng: np.random.Generator, observers: np.ndarray, n: int) -> None:
        """Start an episode; ``observers`` (n_cav,) are the world indices of the CAVs."""
        self.rng, self.observers, self.n = rng, np.asarray(observers), n
        self._ego = np.zeros((len(observers), n, 1))
        self._ego[np.arange(len(observers)), self.observers, 0] = 1.0

    def bind(self, world) -> None:
        """The episode's true world (after :meth:`reset`), for models that read it."""
        self.world = world

    def error(self, time: float) -> np.ndarray:
        """(n_cav, n, 4) error at simulation time ``time`` [s]; own rows zero."""
        return np.zeros((len(self.observers), self.n, 4))

    def decide(self, view: View, live: np.ndarray) -> bool:
        """At a decision of the policy (after the last tick's perception): models that choose
        their error against the policy do so here (:class:`AdvPolicy`) and return True; the
        others keep their stream untouched and return False."""
        return False

    def _targeted(self, mask: np.ndarray) -> np.ndarray:
        """Per-vehicle e0 jittered, for the vehicles in ``mask`` (n,), broadcast to observers."""
        jitter = self.rng.uniform(-self.cfg.target_jitter, self.cfg.target_jitter, (self.n, 4))
        per_vehicle = (self.e0 + jitter) * mask[:, None]
        return per_vehicle[None, :, :] * (1.0 - self._ego)

    def _draw_e0(self) -> np.ndarray:
        mag = self.rng.uniform(*self.cfg.target_magnitude, (self.n, 4))
        return mag * self.rng.choice([-1.0, 1.0], (self.n, 4))


class RandNoise(NoiseModel):
    name = "rand"

    def error(self, time: float) -> np.ndarray:
        b = np.asarray(self.cfg.rand_bound)
        err = self.rng.uniform(-1.0, 1.0, (len(self.observers), self.n, 4)) * b
        return err * (1.0 - self._ego)


class ErrT(NoiseModel):
    name = "err_t"

    def reset(self, rng, observers, n) -> None:
        super().reset(rng, observers, n)
        self.t0 = float(rng.uniform(*self.cfg.err_t_start))
        self.e0 = self._draw_e0()

    def active(self, time: float) -> bool:
        return self.t0 <= time < self.t0 + self.cfg.err_t_duration

    def error(self, time: float) -> np.ndarray:
        if not self.active(time):
            return super().error(time)
        return self._targeted(np.ones(self.n))


class ErrV(NoiseModel):
    name = "err_v"

    def reset(self, rng, observers, n) -> None:
        super().reset(rng, observers, n)
        k = max(1, int(round(self.cfg.err_v_fraction * n)))
        self.subset = np.zeros(n)
        self.subset[rng.choice(n, size=k, replace=False)] = 1.0
        self.e0 = self._draw_e0()

    def error(self, time: float) -> np.ndarray:
        return self._targeted(self.subset)


class AdvCtrl(NoiseModel):
    name = "adv_ctrl"

    def error(self, time: float) -> np.ndarray:
        xy = self.world.state[:, :2]
        sign = np.sign(xy[None, :, :] - xy[self.observers][:, None, :])  # (n_cav, n, 2)
        sign[sign == 0.0] = 1.0
        b = self.cfg.adv_bound
        return np.concatenate([sign * b, sign * b], axis=-1) * (1.0 - self._ego)


class AdvPolicy(NoiseModel):
    """The policy adversary: its error is chosen at each decision (:meth:`decide`) and held."""

    name = "adv_policy"
    probe: Probe | None = None

    def set_probe(self, probe: Probe | None) -> None:
        """The policy to attack (None: none; :meth:`reset` then refuses)."""
        self.probe = probe

    def reset(self, rng, observers, n) -> None:
        if self.probe is None:
            raise NoProbeError(
                "noise adv_policy attacks the high-level policy and needs its probe "
                "(AdvPolicy.set_probe; evaluation sets it for policies with action "
                "probabilities); none was set"
            )
        super().reset(rng, observers, n)
        self.held = super().error(0.0)
        self.last: Attack | None = None  # the last decision's search (its KL, its cost)

    def decide(self, view: View, live: np.ndarray) -> bool:
        """Choose the error of the coming decision period: ``view`` maps an error (n_cav, n, 4)
        to the observations (features, masks) it gives (:data:`View`); ``live`` (n_cav,)
        marks the CAVs still driving. Returns True (the percept must be rebuilt)."""
        assert self.probe is not None  # reset refused otherwise
        cfg = self.cfg
        search = Search(cfg.adv_policy_bound, cfg.adv_policy_vertices, cfg.adv_policy_sweeps)
        free = (1.0 - self._ego[..., 0]) * live[:, None]
        exact = cfg.adv_policy_masks == "exact"
        self.last = attack_policy(self.probe, view, free, search, self.rng, exact)
        self.held = self.last.error
        return True

    def error(self, time: float) -> np.ndarray:
        return self.held


NOISES: dict[str, type[NoiseModel]] = {
    "none": NoiseModel,
    "rand": RandNoise,
    "err_t": ErrT,
    "err_v": ErrV,
    "adv_ctrl": AdvCtrl,
    "adv_policy": AdvPolicy,
}


def make_noise(name: str, cfg: NoiseConfig) -> NoiseModel:
    """Instantiate noise model ``name`` from :data:`NOISES`."""
    if not isinstance(name, str) or name not in NOISES:
        raise ValueError(f"noise: unknown model {name!r}; choose from {sorted(NOISES)}")
    return NOISES[name](cfg)
