"""Intervals against scipy, and aggregation over training seeds."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats as st

from safe_rmm.eval.stats import (
    SeedStat,
    aggregate_cells,
    bootstrap_mean_ci,
    clopper_pearson,
    time_to_destination,
)

from .cells import make_cell


@pytest.mark.parametrize(
    "k,n",
    [
        (0, 1),
        (1, 1),
        (0, 50),
        (1, 50),
        (3, 50),
        (25, 50),
        (49, 50),
        (50, 50),
        (7, 13),
        (0, 200),
        (200, 200),
    ],
)
def test_clopper_pearson_matches_scipy_exact(k, n):
    ref = st.binomtest(k, n).proportion_ci(confidence_level=0.95, method="exact")
    lo, hi = clopper_pearson(k, n)
    assert lo == pytest.approx(ref.low, abs=1e-10)
    assert hi == pytest.approx(ref.high, abs=1e-10)
    assert 0.0 <= lo <= k / n <= hi <= 1.0


def test_clopper_pearson_edges():
    assert clopper_pearson(0, 10)[0] == 0.0
    assert clopper_pearson(10, 10)[1] == 1.0
    assert clopper_pearson(0, 10)[1] == pytest.approx(1 - 0.025 ** (1 / 10))  # closed form
    assert all(math.isnan(v) for v in clopper_pearson(0, 0))
    with pytest.raises(ValueError):
        clopper_pearson(3, 2)


def test_bootstrap_is_deterministic_given_the_seed():
    x = np.random.default_rng(1).normal(3.0, 1.0, 50)
    assert bootstrap_mean_ci(x, seed=7) == bootstrap_mean_ci(x, seed=7)
    assert bootstrap_mean_ci(x, seed=7) != bootstrap_mean_ci(x, seed=8)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_bootstrap_matches_scipy_percentile(seed):
    """Same seed, 2000 resamples each. Tolerance: the Monte-Carlo error of a 2.5 % / 97.5 %
    quantile of B = 2000 bootstrap means is about sqrt(p(1-p)/B) / phi(1.96) = 0.06 standard
    errors of the mean (se = sd / sqrt(n)); we allow 0.5 se (> 5 sigma of the difference of two
    independent estimates) -- and a far smaller difference if both draw the same resamples."""
    x = np.random.default_rng(100 + seed).exponential(2.0, 40)
    se = x.std(ddof=1) / np.sqrt(x.size)
    ref = st.bootstrap(
        (x,),
        np.mean,
        n_resamples=2000,
        method="percentile",
        confidence_level=0.95,
        rng=np.random.default_rng(seed),
    )
    lo, hi = bootstrap_mean_ci(x, seed=seed, n_resamples=2000)
    assert lo == pytest.approx(ref.confidence_interval.low, abs=0.5 * se)
    assert hi == pytest.approx(ref.confidence_interval.high, abs=0.5 * se)
    assert lo < x.mean() < hi


def test_bootstrap_degenerate_inputs():
    assert all(math.isnan(v) for v in bootstrap_mean_ci([]))
    assert bootstrap_mean_ci([2.5]) == (2.5, 2.5)
    assert bootstrap_mean_ci([1.0, np.nan, 1.0]) == (1.0, 1.0)


def test_seed_stat():
    s = SeedStat.of([1.0, 2.0, None, 3.0])
    assert (s.mean, s.std, s.min, s.max, s.n) == (2.0, 1.0, 1.0, 3.0, 3)
    one = SeedStat.of([4.0])
    assert (one.mean, one.std) == (4.0, 0.0)
    assert math.isnan(SeedStat.of([None]).mean)
    assert SeedStat.of([np.inf, 0.5]).min == 0.5  # inf: no constrained neighbour


def test_aggregate_over_training_seeds(multi_seed_cells):
    sums = {(s.scenario, s.noise, s.method): s for s in aggregate_cells(multi_seed_cells)}
    assert len(sums) == 10
    mp = sums[("intersection", "none", "mp")]
    assert mp.train_seeds == [0, 1, 2] and mp.n_seeds == 3
    assert mp.episodes == 30 and mp.collisions == 7 + 8 + 7
    c = mp.stats["collision_episodes"]
    assert c.mean == pytest.approx(22 / 3) and c.std == pytest.approx(np.std([7, 8, 7], ddof=1))
    assert (c.min, c.max) == (7, 8)
    r = mp.stats["efficiency_return_mean"]
    assert r.mean == pytest.approx(3.0) and r.std == pytest.approx(0.1)
    assert mp.returns.shape == (30,)
    assert mp.collision_ci == pytest.approx(clopper_pearson(22, 30))
    assert mp.return_ci[0] < r.mean < mp.return_ci[1]
    rule = sums[("intersection", "none", "rule")]
    assert rule.n_seeds == 1 and rule.stats["collision_episodes"].std == 0.0


def test_aggregate_tolerates_missing_fields():
    cell = {"scenario": "highway", "noise": "none", "method": "mp", "episodes": 0}
    (s,) = aggregate_cells([cell])
    assert math.isnan(s.mean("efficiency_return_mean")) and math.isnan(s.collision_rate)
    assert all(math.isnan(v) for v in s.collision_ci + s.return_ci)


def test_time_to_destination_uses_successful_episodes():
    cell = make_cell("highway", "none", "mp", 2, 1.0, episodes=5)
    # records 2..4 succeed, sim_time = 8.0 + 0.2 k
    assert time_to_destination(cell) == pytest.approx(np.mean([8.4, 8.6, 8.8]))
    cell["records"][3]["time_to_destination"] = 5.0
    assert time_to_destination(cell) == 5.0
    assert math.isnan(time_to_destination(make_cell("highway", "none", "mp", 5, 1.0, 5)))
