"""What one ``safe-rmm reproduce`` invocation does and how long it took: the budget (training
episodes, evaluation episodes, training seeds), the plan (scenarios, methods, noise columns,
workers, overrides) and the wall-clock timer saved to ``timing.json``."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from safe_rmm.eval.evaluate import NOISE_MODELS
from safe_rmm.files import write_json
from safe_rmm.methods import get_method
from safe_rmm.settings import PAPER_SCENARIOS

METHOD_ORDER = ("safe_rmm", "safe_mm", "mcp", "mp", "rule")


@dataclass(frozen=True)
class Budget:
    """How much to train and evaluate: episodes per training run, evaluation episodes per cell,
    number of training seeds."""

    train_episodes: int
    eval_episodes: int
    seeds: int = 1


PAPER = Budget(train_episodes=200, eval_episodes=50)
QUICK = Budget(train_episodes=16, eval_episodes=10)


@dataclass
class Plan:
    """One ``reproduce`` invocation (see :func:`reproduce`)."""

    out: Path
    budget: Budget
    scenarios: tuple[str, ...] = PAPER_SCENARIOS
    methods: tuple[str, ...] = METHOD_ORDER
    workers: int = 2
    ray: str | None = None
    eval_seed: int = 0
    config_file: str | None = None
    sets: tuple[str, ...] = ()
    progress: bool = True
    gifs: bool = True
    noises: tuple[str, ...] = NOISE_MODELS

    def method_noises(self, method: str) -> tuple[str, ...]:
        """The noise columns of ``method``: ``adv_policy`` attacks a policy's action
        distribution, which the rule-based policy does not have (its cell is left out)."""
        if get_method(method).learned:
            return self.noises
        return tuple(n for n in self.noises if n != "adv_policy")


class Timer:
    """Wall-clock seconds: per phase (``wall``: train, evaluate, outputs; they add up to the
    command's time) and per piece of work (``parts``: one training run, one scenario's
    evaluation; runs in parallel overlap). Saved to ``timing.json`` after each addition and
    accumulated over resumed invocations."""

    def __init__(self, path: Path) -> None:
        self.path = path
        saved = json.loads(path.read_text()) if path.exists() else {}
        self.wall: dict[str, float] = saved.get("wall", {})
        self.parts: dict[str, float] = saved.get("parts", {})

    def add(self, name: str, seconds: float) -> None:
        self.parts[name] = self.parts.get(name, 0.0) + seconds
        self._save()

    def phase(self, name: str, seconds: float) -> None:
        self.wall[name] = self.wall.get(name, 0.0) + seconds
        self._save()

    @property
    def total(self) -> float:
        return sum(self.wall.values())

    def _save(self) -> None:
        write_json(self.path, {"wall": self.wall, "total_s": self.total, "parts": self.parts})
