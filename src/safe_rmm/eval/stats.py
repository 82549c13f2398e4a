"""Confidence intervals and aggregation of result cells across training seeds (SPEC 8).

* :func:`clopper_pearson`: exact two-sided interval of a binomial proportion (collision rates).
* :func:`bootstrap_mean_ci`: percentile bootstrap interval of a mean (efficiency returns), from
  a seeded :class:`numpy.random.Generator`, so the same seed gives the same interval.
* :func:`paired_t`: the 95 % t-interval of a mean paired difference (two policies on the same
  episodes).
* :func:`aggregate_cells`: one summary per (scenario, noise, method) from result cells of
  :func:`safe_rmm.eval.evaluate.summarise`, over however many training seeds (``train_seed``)
  there are: per-seed mean, std (``ddof=1``; 0 for one seed), min and max of every cell metric,
  the pooled collision counts, and the intervals on the pooled episodes.

A missing value (``None``, NaN, a cell without ``records``) stays NaN; nothing here raises on
absent data, so tables and figures can render "n/a".
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.stats import beta, t

METRICS = (
    "collision_episodes",
    "collision_events",
    "efficiency_return_mean",
    "success_rate",
    "fallback_rate",
    "min_true_barrier",
    "time_to_destination",
    "episodes",
)


def clopper_pearson(k: int, n: int, alpha: float = 0.05) -> tuple[float, float]:
    """Exact (Clopper-Pearson) ``1 - alpha`` interval of ``k`` successes in ``n`` trials.

    ``lo = Beta(alpha/2; k, n-k+1)`` (0 when k = 0), ``hi = Beta(1-alpha/2; k+1, n-k)`` (1 when
    k = n). ``n = 0`` gives (NaN, NaN).
    """
    k, n = int(k), int(n)
    if n <= 0:
        return math.nan, math.nan
    if not 0 <= k <= n:
        raise ValueError(f"clopper_pearson: need 0 <= k <= n, got k={k}, n={n}")
    lo = 0.0 if k == 0 else float(beta.ppf(alpha / 2, k, n - k + 1))
    hi = 1.0 if k == n else float(beta.ppf(1 - alpha / 2, k + 1, n - k))
    return lo, hi


def paired_t(diff: Iterable[float], level: float = 0.95) -> tuple[float, float, float]:
    """(mean, low, high) of the paired differences ``diff`` (n,): Student's t-interval at
    ``level``; NaNs dropped; fewer than two values give NaN bounds."""
    d = np.asarray(list(diff), dtype=float)
    d = d[~np.isnan(d)]
    if len(d) == 0:
        return math.nan, math.nan, math.nan
    m = float(d.mean())
    if len(d) < 2:
        return m, math.nan, math.nan
    half = float(t.ppf(0.5 + level / 2, len(d) - 1) * d.std(ddof=1) / math.sqrt(len(d)))
    return m, m - half, m + half


def bootstrap_mean_ci(
    values: Iterable[float], seed: int = 0, n_resamples: int = 2000, alpha: float = 0.05
) -> tuple[float, float]:
    """Percentile bootstrap ``1 - alpha`` interval of the mean of ``values`` (n,).

    Resamples with replacement from ``numpy.random.default_rng(seed)`` (deterministic given the
    seed); NaNs are dropped; no value gives (NaN, NaN), one value (v, v).
    """
    x = np.asarray(list(values), dtype=float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return math.nan, math.nan
    if x.size == 1:
        return float(x[0]), float(x[0])
    rng = np.random.default_rng(seed)
    means = np.empty(n_resamples)
    batch = max(1, 2_000_000 // x.size)  # bounded memory for long samples
    for start in range(0, n_resamples, batch):
        m = min(batch, n_resamples - start)
        means[start : start + m] = x[rng.integers(0, x.size, size=(m, x.size))].mean(axis=1)
    lo, hi = np.quantile(means, [alpha / 2, 1 - alpha / 2])
    return float(lo), float(hi)


@dataclass(frozen=True)
class SeedStat:
    """One metric across training seeds: mean, std (ddof=1, 0 for one seed), min, max, count."""

    mean: float = math.nan
    std: float = math.nan
    min: float = math.nan
    max: float = math.nan
    n: int = 0

    @classmethod
    def of(cls, values: Sequence[float | None]) -> SeedStat:
        x = np.array([math.nan if v is None else float(v) for v in values], dtype=float)
        x = x[~np.isnan(x)]  # +-inf is a real value (no constrained neighbour): keep it
        if x.size == 0:
            return cls()
        with np.errstate(invalid="ignore"):
            mean = float(np.mean(x))
            std = float(np.std(x, ddof=1)) if x.size > 1 else 0.0
        return cls(mean, std, float(np.min(x)), float(np.max(x)), int(x.size))


@dataclass
class Summary:
    """The aggregate of the cells of one (scenario, noise, method) over training seeds.

    Attributes:
        stats: metric name (:data:`METRICS`) -> :class:`SeedStat` over the per-seed cells.
        train_seeds: the training seeds (``None`` where a cell had none).
        episodes, collisions: pooled episode and collision-episode counts over all seeds.
        collision_ci: Clopper-Pearson interval of the pooled collision rate.
        returns: pooled per-episode efficiency returns (from ``records``; may be empty).
        return_ci: percentile bootstrap interval of their mean.
    """

    scenario: str
    noise: str
    method: str
    stats: dict[str, SeedStat] = field(default_factory=dict)
    train_seeds: list = field(default_factory=list)
    episodes: int = 0
    collisions: int = 0
    collision_ci: tuple[float, float] = (math.nan, math.nan)
    returns: np.ndarray = field(default_factory=lambda: np.zeros(0))
    return_ci: tuple[float, float] = (math.nan, math.nan)

    @property
    def n_seeds(self) -> int:
        return len(self.train_seeds)

    @property
    def collision_rate(self) -> float:
        return self.collisions / self.episodes if self.episodes else math.nan

    def mean(self, metric: str) -> float:
        return self.stats.get(metric, SeedStat()).mean


def method_key(cell: dict) -> str:
    """The row key of a cell: its ``method``, else its ``policy`` label."""
    return str(cell.get("method") or cell.get("policy") or "?")


def time_to_destination(cell: dict) -> float:
    """Mean time [s] until every CAV arrived, over the episodes in which all of them did.

    Uses a per-episode ``time_to_destination`` in ``records`` when present; otherwise the
    episode's ``sim_time`` of records with ``success == 1`` (the episode ends when the last CAV
    is done, so that is the arrival time of the last CAV, to one decision period). NaN if none.
    """
    if cell.get("time_to_destination") is not None:
        return float(cell["time_to_destination"])
    recs = cell.get("records") or []
    vals = [r["time_to_destination"] for r in recs if r.get("time_to_destination") is not None]
    if not vals:
        vals = [
            r["sim_time"]
            for r in recs
            if r.get("success", 0.0) >= 1.0 - 1e-9 and r.get("sim_time") is not None
        ]
    return float(np.mean(vals)) if vals else math.nan


def _metric(cell: dict, name: str) -> float:
    if name == "time_to_destination":
        return time_to_destination(cell)
    v = cell.get(name)
    return math.nan if v is None else float(v)


def aggregate_cells(
    cells: Iterable[dict], seed: int = 0, n_resamples: int = 2000, alpha: float = 0.05
) -> list[Summary]:
    """One :class:`Summary` per (scenario, noise, method), in order of first appearance.

    Cells of the same key are the training seeds of that key. The bootstrap of every summary
    uses the same ``seed`` (deterministic output).
    """
    groups: dict[tuple[str, str, str], list[dict]] = {}
    for c in cells:
        key = (str(c.get("scenario")), str(c.get("noise")), method_key(c))
        groups.setdefault(key, []).append(c)
    out = []
    for (scenario, noise, method), group in groups.items():
        s = Summary(scenario, noise, method)
        s.stats = {m: SeedStat.of([_metric(c, m) for c in group]) for m in METRICS}
        s.train_seeds = [c.get("train_seed") for c in group]
        s.episodes = int(sum(int(c.get("episodes") or 0) for c in group))
        s.collisions = int(sum(int(c.get("collision_episodes") or 0) for c in group))
        s.collision_ci = clopper_pearson(s.collisions, s.episodes, alpha)
        s.returns = np.array(
            [r["efficiency_return"] for c in group for r in (c.get("records") or [])], dtype=float
        )
        s.return_ci = bootstrap_mean_ci(s.returns, seed, n_resamples, alpha)
        out.append(s)
    return out
