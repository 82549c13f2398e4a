"""Training and validation curves (eval/training_curves.py) write non-empty PNGs from fixture
logs and validation files; smoothing and bands are right; the figures say what they show."""

from __future__ import annotations

import numpy as np
import pytest

from safe_rmm.eval import training_curves as training_curves_module
from safe_rmm.eval.training_curves import (
    curve_band,
    episode_series,
    load_log,
    moving_average,
    training_curves,
    training_figures,
    validation_curves,
    validation_series,
)

from .cells import write_log
from .figure_texts import figure_texts, png_shape


def test_moving_average_matches_a_loop():
    x = np.array([1.0, 3.0, np.nan, 5.0, 7.0, 9.0])
    w = 3
    ref = []
    for k in range(len(x)):
        win = x[max(0, k - w + 1) : k + 1]
        ref.append(np.nanmean(win))
    assert moving_average(x, w) == pytest.approx(np.array(ref))
    assert moving_average(x[:2], 1) == pytest.approx(x[:2])


def test_curve_band_over_seeds():
    runs = [np.array([0.0, 1.0, 2.0]), np.array([2.0, 3.0]), np.array([1.0, 2.0, 3.0, 4.0])]
    mean, lo, hi = curve_band(runs, window=1)
    assert mean == pytest.approx([1.0, 2.0, 2.5, 4.0])
    assert lo == pytest.approx([0.0, 1.0, 2.0, 4.0]) and hi == pytest.approx([2.0, 3.0, 3.0, 4.0])
    m2, lo2, hi2 = curve_band(runs, window=1, band="std")
    assert hi2 - m2 == pytest.approx([np.std([0, 2, 1]), np.std([1, 3, 2]), 0.5, 0.0])
    with pytest.raises(ValueError):
        curve_band(runs, band="iqr")


def test_training_curves_from_run_folders_and_lists(tmp_path):
    runs = {}
    for m, slope in (("safe_rmm", 0.02), ("safe_mm", 0.018), ("mcp", 0.01), ("mp", 0.015)):
        runs[m] = []
        for s in range(3):
            d = tmp_path / "runs" / f"{m}_{s}"
            write_log(d, 40 + 5 * s, slope, s)  # runs of unequal length
            runs[m].append(d)
    rows = load_log(runs["mp"][0])
    assert len(rows) == 40 and rows[3]["episode"] == 3
    assert episode_series(rows) == pytest.approx([r["efficiency_return"] for r in rows])
    out = training_curves(runs, tmp_path / "figures" / "training_intersection.png", window=5)
    h, w = png_shape(out)
    assert w > h > 100
    # loaded per-episode lists (rows or plain numbers), a single seed, band = std
    lists = {
        "safe_rmm": [load_log(runs["safe_rmm"][0])],
        "safe_mm": [[0.1 * k for k in range(30)]],
        "mp": [tmp_path / "no_such_run"],
    }  # a run without a log is skipped
    assert episode_series(tmp_path / "no_such_run").size == 0
    paths = training_figures(
        {"highway": lists, "intersection": runs}, tmp_path / "figs", band="std"
    )
    assert [p.name for p in paths] == ["training_highway.png", "training_intersection.png"]
    for p in paths:
        png_shape(p)


def test_validation_curves_from_validation_csv(tmp_path):
    runs = {"safe_rmm": [], "safe_mm": [tmp_path / "no_validation"]}
    for s in range(3):
        d = tmp_path / f"rmm_{s}"
        d.mkdir()
        vals = [4.0 + 0.1 * s, 4.5, 4.4 + 0.05 * s]
        best = int(np.argmax(vals))
        lines = ["episode,efficiency_return,return,collisions,fallback_rate,best"]
        lines += [
            f"{20 * (k + 1)},{v},{v},0,0,{k <= best and v == max(vals[: k + 1])}"
            for k, v in enumerate(vals)
        ]
        (d / "validation.csv").write_text("\n".join(lines) + "\n")
        runs["safe_rmm"].append(d)
    ep, val, best = validation_series(runs["safe_rmm"][2])
    assert ep.tolist() == [20, 40, 60] and val[1] == 4.5 and best == 40  # a tie keeps 40
    assert validation_series(tmp_path / "no_validation")[0].size == 0
    png_shape(validation_curves(runs, tmp_path / "validation.png"))
    assert validation_curves({"safe_mm": runs["safe_mm"]}, tmp_path / "none.png") is None
    assert not (tmp_path / "none.png").exists()


def test_training_curves_say_what_they_show(monkeypatch):
    one = {"mp": [[1.0, 2.0, 3.0]]}
    text = figure_texts(
        monkeypatch, training_curves_module, lambda: training_curves(one, "x.png", window=2)
    )
    assert "one training seed per method" in text and "band" not in text
    three = {"mp": [[1.0, 2.0], [2.0, 3.0], [0.0, 1.0]]}
    text = figure_texts(
        monkeypatch, training_curves_module, lambda: training_curves(three, "x.png", window=2)
    )
    assert "band: min-max" in text and "MP (3 seeds)" in text
