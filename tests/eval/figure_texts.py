"""Helpers of the figure tests: a written PNG is a real drawing; the texts a figure shows."""

from __future__ import annotations

import numpy as np
from PIL import Image


def figure_texts(monkeypatch, module, draw) -> str:
    """Every text of the figure ``draw()`` makes (titles, labels, legend, footnotes); ``module``
    is the figure's module, whose ``save`` is replaced so that nothing is written."""
    seen = []
    monkeypatch.setattr(module, "save", lambda fig, out: seen.append(fig) or out)
    draw()
    fig = seen[0]
    texts = [t.get_text() for t in fig.findobj(lambda a: hasattr(a, "get_text"))]
    return " ".join(texts)


def png_shape(path) -> tuple[int, int]:
    """(height, width) of the PNG at ``path`` [pixels], after checking that it is a drawing."""
    assert path.exists() and path.stat().st_size > 2000
    with Image.open(path) as img:
        assert img.format == "PNG"
        arr = np.asarray(img.convert("RGB"))
    assert arr.std() > 5  # something is drawn, not a blank canvas
    return arr.shape[:2]
