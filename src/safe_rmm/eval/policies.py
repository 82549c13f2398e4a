"""Picklable high-level policy factories (so evaluation can run in worker processes)."""

from __future__ import annotations

from dataclasses import dataclass

from safe_rmm.baselines.rule import RulePolicy
from safe_rmm.baselines.rule_config import RuleConfig
from safe_rmm.config import ConfigError
from safe_rmm.env.noise import AdvPolicy


@dataclass(frozen=True)
class PolicySpec:
    """``kind`` is ``scripted`` (``name`` from SCRIPTED), ``rule`` (its section ``rule``, the
    run config's ``cfg.rule``), or ``learned`` (``run``, its ``checkpoint``: ``best`` validated
    or ``last``)."""

    kind: str
    name: str = ""
    run: str | None = None
    checkpoint: str = "best"
    rule: RuleConfig | None = None

    def __post_init__(self) -> None:
        if self.kind == "rule" and self.rule is None:
            raise ValueError("PolicySpec('rule') needs its section: rule=cfg.rule")

    def __call__(self, env):
        """The policy for ``env``; under noise ``adv_policy`` it is also the adversary's probe
        (:func:`attach_probe`)."""
        policy = self._build(env)
        attach_probe(env, policy)
        return policy

    def _build(self, env):
        if self.kind == "scripted":
            from safe_rmm.baselines.scripted import SCRIPTED

            return SCRIPTED[self.name](env)
        if self.kind == "rule":
            return RulePolicy(env, self.rule)
        if self.kind == "learned":
            import torch

            from safe_rmm.eval.training import load_run

            # its forward passes are tiny (one row per CAV): a second torch thread only adds
            # wake-ups, about 40x per call on a loaded 2-core machine. Spawned evaluation
            # workers set this already; an in-process evaluation plays like them.
            torch.set_num_threads(1)
            return load_run(self.run, self.checkpoint)[2]
        raise ValueError(f"unknown policy kind {self.kind!r}")


def attach_probe(env, policy) -> None:
    """Under noise ``adv_policy``, make ``policy`` the adversary's target: its
    ``probabilities(features, masks)`` (learned policies; the scripted ``keep_lane_max`` and
    ``free_lane``). A policy without them (``rule``, ``random``, the crossing-order ones, which
    read more than their observation or draw their own randomness) is refused here."""
    if not isinstance(env.noise, AdvPolicy):
        return
    probe = getattr(policy, "probabilities", None)
    if probe is None:
        name = getattr(policy, "name", type(policy).__name__)
        raise ConfigError(
            f"noise adv_policy attacks the policy's action distribution; policy {name!r} "
            "offers none (learned policies, keep_lane_max and free_lane do)"
        )
    env.noise.set_probe(probe)
