"""The figures' shared look (eval/figure_style.py): a colour per method, the PNG writer and the
legend outside the axes."""

from __future__ import annotations

from matplotlib.figure import Figure
from matplotlib.transforms import Bbox

from safe_rmm.eval.figure_style import COLOURS, colour, legend_outside, save
from safe_rmm.eval.table_model import METHOD_ORDER

from .figure_texts import png_shape


def test_every_method_keeps_its_own_colour_and_others_get_the_extras():
    known = [colour(m, k) for k, m in enumerate(METHOD_ORDER)]
    assert len(set(known)) == len(known) == len(METHOD_ORDER)
    assert all(colour(m, 3) == COLOURS[m] for m in METHOD_ORDER)  # k matters only for others
    extras = [colour("unregistered", k) for k in range(5)]
    assert len(set(extras)) == 5 and not set(extras) & set(COLOURS.values())
    assert colour("unregistered", 5) == colour("unregistered", 0)  # the extras cycle


def test_save_writes_a_png_of_the_figure_size_into_a_new_folder(tmp_path):
    fig = Figure(figsize=(2.0, 1.0))
    fig.add_subplot().plot([0, 1], [0, 1])
    out = save(fig, tmp_path / "new" / "deeper" / "line.png")
    assert out == tmp_path / "new" / "deeper" / "line.png"
    assert png_shape(out) == (120, 240)  # 120 dpi


def test_legend_sits_right_of_the_axes_and_only_when_something_is_drawn():
    fig = Figure(figsize=(4.0, 3.0))
    empty, drawn = fig.subplots(1, 2)
    legend_outside(empty)
    assert empty.get_legend() is None  # nothing drawn: no legend
    drawn.plot([0, 1], [1, 0], label="MP")
    legend_outside(drawn)
    legend = drawn.get_legend()
    assert [t.get_text() for t in legend.get_texts()] == ["MP"]
    anchor = legend.get_bbox_to_anchor().transformed(drawn.transAxes.inverted())
    assert isinstance(anchor, Bbox) and anchor.x0 > 1.0  # right of the axes, not over a curve
