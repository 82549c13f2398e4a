"""The look shared by the reproduction's figures: method colours, the PNG writer, the legend.

Every figure is drawn with matplotlib's object API on an Agg canvas (no pyplot, no display, no
global backend switch), so it is safe in worker processes and headless machines: :func:`save`
attaches the canvas and writes the PNG. A method keeps its colour in every figure
(:func:`colour`); a legend sits outside the axes (:func:`legend_outside`).
"""

from __future__ import annotations

from pathlib import Path

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

COLOURS = {
    "safe_rmm": "#2ca02c",
    "safe_mm": "#1f77b4",
    "mcp": "#ff7f0e",
    "mp": "#d62728",
    "rule": "#9467bd",
}
_EXTRA = ("#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf")


def colour(method: str, k: int = 0) -> str:
    """The colour of ``method`` in every figure; a method without one gets the ``k``-th extra."""
    return COLOURS.get(method, _EXTRA[k % len(_EXTRA)])


def save(fig: Figure, out_path) -> Path:
    """Write ``fig`` as a 120 dpi PNG to ``out_path`` (its folder made if absent); the path."""
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    FigureCanvasAgg(fig)
    fig.savefig(out, dpi=120)
    return out


def legend_outside(ax) -> None:
    """The legend to the right of the axes, where it cannot hide a curve."""
    if ax.lines:
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
