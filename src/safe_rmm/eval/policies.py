"""Picklable high-level policy factories (so evaluation can run in worker processes)."""

from __future__ import annotations

from dataclasses import dataclass

from safe_rmm.baselines.rule import RulePolicy
from safe_rmm.baselines.rule_config import RuleConfig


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
        if self.kind == "scripted":
            from safe_rmm.baselines.scripted import SCRIPTED

            return SCRIPTED[self.name](env)
        if self.kind == "rule":
            return RulePolicy(env, self.rule)
        if self.kind == "learned":
            from safe_rmm.eval.training import load_run

            return load_run(self.run, self.checkpoint)[2]
        raise ValueError(f"unknown policy kind {self.kind!r}")
