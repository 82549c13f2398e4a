"""Paired comparisons on the same episodes (eval.table_pairs) and the paired t-interval."""

from __future__ import annotations

import numpy as np
from scipy import stats

from safe_rmm.eval.stats import paired_t
from safe_rmm.eval.table_pairs import pair_rows, write_pairs


def _cell(method: str, noise: str, returns, collided=(), seeds=None, train_seed=0) -> dict:
    seeds = list(range(len(returns))) if seeds is None else seeds
    records = [
        {"seed": s, "efficiency_return": r, "collided": s in collided}
        for s, r in zip(seeds, returns, strict=True)
    ]
    return {
        "scenario": "highway",
        "noise": noise,
        "method": method,
        "train_seed": train_seed,
        "records": records,
    }


def test_paired_t_is_scipys_interval_of_the_mean_difference():
    rng = np.random.default_rng(0)
    d = rng.normal(0.3, 1.0, 40)
    m, lo, hi = paired_t(d)
    want = stats.ttest_1samp(d, 0.0).confidence_interval(0.95)
    assert m == d.mean()
    np.testing.assert_allclose((lo, hi), (want.low, want.high), rtol=1e-12)
    assert np.isnan(paired_t([1.0])[1]) and np.isnan(paired_t([])[0])


def test_episodes_are_matched_by_seed_and_only_those_both_played_count():
    a = [1.0, 2.0, 3.0, 4.0]
    cells = [
        _cell("safe_rmm", "none", a, collided={3}),
        # the same episodes in another order, one of them missing, one extra
        _cell("safe_mm", "none", [3.5, 0.5, 1.0, 9.0], seeds=[3, 0, 1, 7]),
    ]
    (row,) = [r for r in pair_rows(cells) if r["kind"] == "methods"]
    # seeds 0, 1, 3: differences 0.5, 1.0, 0.5
    assert row["episodes"] == 3 and np.isclose(row["diff"], 2.0 / 3.0)
    assert row["low"] < row["diff"] < row["high"] and row["collisions"] == 1


def test_a_noise_costs_its_paired_difference_to_the_noise_free_cell(tmp_path):
    clean = _cell("mp", "none", [5.0, 5.0, 5.0])
    noisy = _cell("mp", "adv_policy", [4.0, 4.1, 3.9], collided={0, 2})
    (row,) = pair_rows([clean, noisy])
    assert (row["kind"], row["noise"], row["a"]) == ("attacks", "adv_policy", "mp")
    assert np.isclose(row["diff"], -1.0) and row["high"] < 0.0 and row["collisions"] == 2
    md, csv = write_pairs([clean, noisy], tmp_path)
    assert "| highway | MP | adv_policy | 3 | -1.000 |" in md.read_text()
    assert csv.read_text().splitlines()[1].startswith("attacks,highway,adv_policy,mp,mp,3,")


def test_without_a_partner_there_is_no_row():
    assert pair_rows([_cell("safe_rmm", "rand", [1.0, 2.0])]) == []
