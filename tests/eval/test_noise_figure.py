"""The noise comparison (eval/noise_figure.py) writes non-empty PNGs from fixture cells and
says what its bars and error bars are."""

from __future__ import annotations

from safe_rmm.eval import noise_figure
from safe_rmm.eval.noise_figure import noise_comparison

from .figure_texts import figure_texts, png_shape


def test_noise_comparison(single_seed_cells, multi_seed_cells, tmp_path):
    png_shape(noise_comparison(single_seed_cells, tmp_path / "noise.png"))  # with missing cells
    png_shape(noise_comparison(multi_seed_cells, tmp_path / "noise_seeds.png"))


def test_noise_comparison_says_what_it_shows(monkeypatch, single_seed_cells, multi_seed_cells):
    text = figure_texts(
        monkeypatch, noise_figure, lambda: noise_comparison(single_seed_cells, "x.png")
    )
    assert "collision episodes (of 10)" in text  # the fixture cells hold 10 episodes
    assert "bars: one training seed" in text and "Clopper-Pearson" in text
    text = figure_texts(
        monkeypatch, noise_figure, lambda: noise_comparison(multi_seed_cells, "x.png")
    )
    assert "bars: mean over training seeds" in text
