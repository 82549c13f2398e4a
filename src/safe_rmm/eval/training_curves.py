"""Training figures of a reproduction: training and validation curves (paper Figs. 5-6).

* :func:`training_curves`: discounted efficiency return per training episode of every learned
  method, smoothed by a trailing moving average (``window`` episodes) per run, then the mean
  over training seeds with a min-max (or +-std) band.
* :func:`validation_curves`: the greedy policy's efficiency return on the held-out validation
  episodes (``validation.csv`` of each run), mean over training seeds with a min-max band, and
  each run's kept best policy marked.
* :func:`training_figures`: one such figure per scenario, ``training_<scenario>.png``, and
  ``validation_<scenario>.png`` where the runs validated.

The series come from the run folders (:func:`load_log`, :func:`episode_series`,
:func:`validation_series`). A band or "mean over seeds" is claimed only when some method has more
than one training seed; legends sit outside the axes (:mod:`~safe_rmm.eval.figure_style`).
"""

from __future__ import annotations

import csv
import json
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from safe_rmm.eval.figure_style import colour, legend_outside, save
from safe_rmm.eval.table_model import METHOD_ORDER, method_name


def load_log(run) -> list[dict]:
    """Rows of a run's ``log.jsonl`` (``run``: the run folder or the file), blank lines skipped."""
    path = Path(run)
    if path.is_dir():
        path = path / "log.jsonl"
    with open(path) as fh:
        return [json.loads(line) for line in fh if line.strip()]


def episode_series(run, metric: str = "efficiency_return") -> np.ndarray:
    """(episodes,) values of ``metric`` by episode (NaN where absent) of one run.

    ``run``: a run folder / log file, a list of log rows (dicts with ``episode``), or a list of
    numbers (one per episode). A run without a log gives an empty series.
    """
    if isinstance(run, str | Path):
        try:
            rows = load_log(run)
        except FileNotFoundError:
            return np.zeros(0)
    else:
        rows = list(run)
    if rows and not isinstance(rows[0], Mapping):
        return np.asarray(rows, dtype=float)
    eps = [int(r.get("episode", k)) for k, r in enumerate(rows)]
    out = np.full(max(eps, default=-1) + 1, np.nan)
    for e, r in zip(eps, rows, strict=True):
        v = r.get(metric)
        out[e] = np.nan if v is None else float(v)
    return out


def moving_average(x: np.ndarray, window: int) -> np.ndarray:
    """Trailing mean over the last ``window`` values (fewer at the start), ignoring NaNs."""
    x = np.asarray(x, dtype=float)
    if window <= 1 or x.size == 0:
        return x.copy()
    ok = np.isfinite(x)
    csum = np.concatenate([[0.0], np.cumsum(np.where(ok, x, 0.0))])
    cnt = np.concatenate([[0], np.cumsum(ok)])
    hi = np.arange(1, x.size + 1)
    lo = np.maximum(hi - window, 0)
    n = cnt[hi] - cnt[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, (csum[hi] - csum[lo]) / n, np.nan)


def curve_band(
    series: Sequence[np.ndarray], window: int = 10, band: str = "minmax"
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(mean, lo, hi) over runs of the smoothed series, NaN-padded to the longest run."""
    n = max((len(s) for s in series), default=0)
    mat = np.full((len(series), n), np.nan)
    for k, s in enumerate(series):
        mat[k, : len(s)] = moving_average(s, window)
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN columns -> NaN, as wanted
        mean = np.nanmean(mat, axis=0)
        if band == "minmax":
            lo, hi = np.nanmin(mat, axis=0), np.nanmax(mat, axis=0)
        elif band == "std":
            sd = np.nanstd(mat, axis=0)
            lo, hi = mean - sd, mean + sd
        else:
            raise ValueError(f"band: unknown {band!r}; choose 'minmax' or 'std'")
    return mean, lo, hi


def training_curves(
    runs: Mapping[str, Sequence],
    out_path,
    window: int = 10,
    band: str = "minmax",
    metric: str = "efficiency_return",
    title: str | None = None,
) -> Path:
    """Plot training curves of every method in ``runs`` to the PNG ``out_path``.

    Args:
        runs: method -> its training runs (one per training seed), each a run folder with a
            ``log.jsonl``, a list of its rows, or a list of per-episode values.
        window: moving-average window [episodes]; band: ``"minmax"`` or ``"std"`` over seeds.
        metric: the log field plotted (default the discounted efficiency return).
    """
    fig = Figure(figsize=(7.6, 4.0))
    ax = fig.add_subplot()
    methods = [m for m in METHOD_ORDER if m in runs] + [m for m in runs if m not in METHOD_ORDER]
    seeds = 0
    for k, m in enumerate(methods):
        series = [episode_series(r, metric) for r in runs[m]]
        if not series or not any(np.isfinite(s).any() for s in series):
            continue
        mean, lo, hi = curve_band(series, window, band)
        ep = np.arange(len(mean))
        c = colour(m, k)
        label = method_name(m) + (f" ({len(series)} seeds)" if len(series) > 1 else "")
        ax.plot(ep, mean, color=c, lw=1.6, label=label)
        seeds = max(seeds, len(series))
        if len(series) > 1:
            ax.fill_between(ep, lo, hi, color=c, alpha=0.2, lw=0)
    ax.set_xlabel("training episode")
    ax.set_ylabel("discounted efficiency return" if metric == "efficiency_return" else metric)
    spread = "min-max" if band == "minmax" else "±1 std"
    what = (
        f"mean over training seeds, band: {spread}" if seeds > 1 else "one training seed per method"
    )
    ax.set_title(f"{title or 'Training'}\n{window}-episode moving average, {what}", fontsize=9)
    ax.grid(alpha=0.3)
    legend_outside(ax)
    fig.tight_layout()
    return save(fig, out_path)


def validation_series(run) -> tuple[np.ndarray, np.ndarray, int | None]:
    """(episodes, efficiency returns, episode of the kept best or None) of a run folder's
    ``validation.csv``; empty arrays when it has none."""
    path = Path(run) / "validation.csv" if isinstance(run, str | Path) else None
    if path is None or not path.exists():
        return np.zeros(0, int), np.zeros(0), None
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    ep = np.array([int(r["episode"]) for r in rows], dtype=int)
    val = np.array([float(r["efficiency_return"]) for r in rows])
    best = [int(r["episode"]) for r in rows if r.get("best") == "True"]
    return ep, val, (best[-1] if best else None)


def validation_curves(
    runs: Mapping[str, Sequence], out_path, title: str | None = None
) -> Path | None:
    """Plot the validation curves of every method in ``runs`` (method -> run folders) to the
    PNG ``out_path``; None (nothing written) when no run has a ``validation.csv``."""
    fig = Figure(figsize=(7.6, 4.0))
    ax = fig.add_subplot()
    methods = [m for m in METHOD_ORDER if m in runs] + [m for m in runs if m not in METHOD_ORDER]
    seeds = 0
    for k, m in enumerate(methods):
        got = [validation_series(r) for r in runs[m]]
        got = [g for g in got if g[0].size]
        if not got:
            continue
        seeds = max(seeds, len(got))
        common = sorted(set.intersection(*(set(g[0].tolist()) for g in got)))
        mat = np.array([[g[1][list(g[0]).index(e)] for e in common] for g in got])
        c = colour(m, k)
        label = method_name(m) + (f" ({len(got)} seeds)" if len(got) > 1 else "")
        ax.plot(common, mat.mean(0), color=c, lw=1.6, marker="o", ms=3, label=label)
        if len(got) > 1:
            ax.fill_between(common, mat.min(0), mat.max(0), color=c, alpha=0.2, lw=0)
        for ep, val, best in got:
            if best is not None:
                ax.plot([best], [val[list(ep).index(best)]], marker="*", ms=9, color=c, ls="")
    if not ax.lines:
        return None
    ax.set_xlabel("training episode")
    ax.set_ylabel("discounted efficiency return (greedy)")
    what = "mean over training seeds, band: min-max" if seeds > 1 else "one training seed"
    ax.set_title(
        f"{title or 'Validation'}: the greedy policy on held-out episodes\n{what}, *: kept policy",
        fontsize=9,
    )
    ax.grid(alpha=0.3)
    legend_outside(ax)
    fig.tight_layout()
    return save(fig, out_path)


def training_figures(
    runs_by_scenario: Mapping[str, Mapping[str, Sequence]], out_dir, **kwargs
) -> list[Path]:
    """``out_dir/training_<scenario>.png`` per scenario (``kwargs`` go to training_curves)."""
    title = kwargs.pop("title", None)
    out = [
        training_curves(
            runs,
            Path(out_dir) / f"training_{sc}.png",
            title=title or f"Training in {sc.capitalize()}",
            **kwargs,
        )
        for sc, runs in runs_by_scenario.items()
    ]
    for sc, runs in runs_by_scenario.items():
        path = validation_curves(
            runs, Path(out_dir) / f"validation_{sc}.png", f"Validation in {sc.capitalize()}"
        )
        out += [path] if path is not None else []
    return out
