"""Ramps of kappa and epsilon over training episodes (zero at the start, SPEC 5)."""

from __future__ import annotations


def ramp(episode: int, total: int, start: float, maximum: float, kind: str = "linear") -> float:
    """Value at ``episode`` of ``total``: 0 until ``start * total``, then up to ``maximum``.

    ``linear`` grows proportionally, ``exp`` as the cube of the linear share (slow start),
    ``constant`` is ``maximum`` throughout.
    """
    if kind == "constant":
        return maximum
    begin = start * total
    share = min(max((episode - begin) / max(total - begin, 1e-9), 0.0), 1.0)
    return maximum * (share**3 if kind == "exp" else share)
