"""The noise comparison of a reproduction: collisions and efficiency per noise model and method.

:func:`noise_comparison` draws grouped bars of collision episodes (of the N evaluation episodes
of a cell) and efficiency return per noise model and method, one column of panels per scenario,
with the 95 % intervals of :mod:`safe_rmm.eval.stats`; a footnote says what the bars and error
bars are. Bars are "mean over training seeds" only when some cell has more than one training
seed; the legend sits above the panels.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from safe_rmm.eval.figure_style import colour, save
from safe_rmm.eval.stats import aggregate_cells
from safe_rmm.eval.table_model import (
    METHOD_ORDER,
    NOISE_MD,
    NOISE_ORDER,
    SCENARIO_ORDER,
    method_name,
)

NOISE_LABEL = {"none": "None", "rand": "$e^{rand}$", "err_v": r"$ERR^{V}$", "err_t": r"$ERR^{T}$"}


def noise_comparison(cells: Sequence[dict], out_path, seed: int = 0) -> Path:
    """Grouped bars per scenario: collision episodes (top) and efficiency return (bottom).

    One group per noise model, one bar per method; error bars are the 95 % intervals of
    :mod:`safe_rmm.eval.stats` (Clopper-Pearson of the pooled collision rate times the
    episodes per seed; bootstrap of the return). Missing cells leave a gap marked "n/a".
    """
    sums = {(s.scenario, s.noise, s.method): s for s in aggregate_cells(cells, seed=seed)}
    keys = list(sums)
    scen = [s for s in SCENARIO_ORDER if any(k[0] == s for k in keys)] + sorted(
        {k[0] for k in keys} - set(SCENARIO_ORDER)
    )
    noises = [n for n in NOISE_ORDER if any(k[1] == n for k in keys)] + sorted(
        {k[1] for k in keys} - set(NOISE_ORDER)
    )
    methods = [m for m in METHOD_ORDER if any(k[2] == m for k in keys)] + sorted(
        {k[2] for k in keys} - set(METHOD_ORDER)
    )
    ncol = max(len(scen), 1)
    fig = Figure(figsize=(4.8 * ncol, 6.0))
    axes = fig.subplots(2, ncol, squeeze=False)
    width = 0.8 / max(len(methods), 1)
    x = np.arange(len(noises))
    for c, sc in enumerate(scen):
        for k, m in enumerate(methods):
            pos = x - 0.4 + width * (k + 0.5)
            got = [sums.get((sc, nz, m)) for nz in noises]
            coll, cerr, ret, rerr = _bars(got)
            kw = {"color": colour(m, k), "width": width, "label": method_name(m)}
            axes[0, c].bar(pos, coll, yerr=cerr, capsize=2, **kw)
            axes[1, c].bar(pos, ret, yerr=rerr, capsize=2, **kw)
            for p, s in zip(pos, got, strict=True):
                if s is None:
                    for ax in axes[:, c]:
                        ax.text(p, 0, "n/a", rotation=90, ha="center", va="bottom", fontsize=6)
        axes[0, c].set_title(sc.capitalize())
        for ax in axes[:, c]:
            ax.set_xticks(x, [NOISE_LABEL.get(n, NOISE_MD.get(n, n)) for n in noises])
            ax.grid(axis="y", alpha=0.3)
    axes[0, 0].set_ylabel(f"collision episodes (of {_per_cell(sums.values())})")
    axes[1, 0].set_ylabel("mean discounted efficiency return")
    fig.tight_layout(rect=(0, 0.05, 1, 0.93))
    if methods:
        handles, labels = axes[0, 0].get_legend_handles_labels()
        fig.legend(handles, labels, loc="upper center", ncol=len(methods), fontsize=8)
    seeds = max((s.n_seeds for s in sums.values()), default=1)
    bars = "mean over training seeds" if seeds > 1 else "one training seed"
    fig.text(
        0.5,
        0.01,
        f"bars: {bars} (RULE: no training); error bars: 95 % intervals "
        "(Clopper-Pearson for collision episodes, bootstrap for the return)",
        ha="center",
        fontsize=8,
    )
    return save(fig, out_path)


def _per_cell(summaries) -> str:
    """The evaluation episodes per cell and training seed: ``50``, or ``10-50`` if mixed."""
    per = sorted({int(round(s.episodes / max(s.n_seeds, 1))) for s in summaries})
    return "?" if not per else str(per[0]) if len(per) == 1 else f"{per[0]}-{per[-1]}"


def _bars(got):
    """(collisions, their error (2, n), returns, their error (2, n)) of summaries or None."""
    coll, ret = np.full(len(got), np.nan), np.full(len(got), np.nan)
    cerr, rerr = np.zeros((2, len(got))), np.zeros((2, len(got)))
    for j, s in enumerate(got):
        if s is None:
            continue
        coll[j] = s.mean("collision_episodes")
        per = s.episodes / max(s.n_seeds, 1)
        lo, hi = s.collision_ci
        if not math.isnan(lo):
            cerr[:, j] = (max(coll[j] - lo * per, 0.0), max(hi * per - coll[j], 0.0))
        ret[j] = s.mean("efficiency_return_mean")
        lo, hi = s.return_ci
        if not math.isnan(lo):
            rerr[:, j] = (max(ret[j] - lo, 0.0), max(hi - ret[j], 0.0))
    return coll, cerr, ret, rerr
