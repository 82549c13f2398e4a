"""Collision detection between true oriented vehicle rectangles (separating-axis test).

Two convex rectangles are disjoint iff one of their four edge normals separates their
projections. Touching (zero gap) counts as a collision: safety margins are the controller's job,
the checker must never hide a contact.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def _corners(x, y, psi, length, width):
    """The four corners of a rectangle, front-left first and then clockwise when seen with the
    front up, as a tuple of (x, y) pairs [m] (no allocation)."""
    c, s = np.cos(psi), np.sin(psi)
    hl, hw = 0.5 * length, 0.5 * width
    lc, ls, wc, ws = hl * c, hl * s, hw * c, hw * s
    return (
        (x + lc - ws, y + ls + wc),
        (x + lc + ws, y + ls - wc),
        (x - lc + ws, y - ls - wc),
        (x - lc - ws, y - ls + wc),
    )


@njit(cache=True)
def rect_overlap(xa, ya, pa, la, wa, xb, yb, pb, lb, wb):
    """True when the rectangles (centre, heading, length, width) overlap or touch."""
    dx, dy = xb - xa, yb - ya
    # same 1e-9 tolerance as the axis test below, so that corner-to-corner contact (centre
    # distance equal to the sum of the radii) is not lost to rounding
    r_sum = 0.5 * (np.sqrt(la * la + wa * wa) + np.sqrt(lb * lb + wb * wb)) + 1e-9
    if dx * dx + dy * dy > r_sum * r_sum:
        return False  # farther apart than the circumscribed circles
    ca = _corners(xa, ya, pa, la, wa)
    cb = _corners(xb, yb, pb, lb, wb)
    axes = (
        (np.cos(pa), np.sin(pa)),
        (-np.sin(pa), np.cos(pa)),
        (np.cos(pb), np.sin(pb)),
        (-np.sin(pb), np.cos(pb)),
    )
    for k in range(4):
        ax, ay = axes[k]
        amin, amax = 1e300, -1e300
        bmin, bmax = 1e300, -1e300
        for m in range(4):
            pa_ = ca[m][0] * ax + ca[m][1] * ay
            pb_ = cb[m][0] * ax + cb[m][1] * ay
            amin, amax = min(amin, pa_), max(amax, pa_)
            bmin, bmax = min(bmin, pb_), max(bmax, pb_)
        if amax < bmin - 1e-9 or bmax < amin - 1e-9:
            return False
    return True


@njit(cache=True)
def overlap_matrix(state, length, width):
    """Pairwise overlap of all vehicles; ``state`` (n, >=3: x, y, psi) -> bool (n, n), upper."""
    n = state.shape[0]
    out = np.zeros((n, n), dtype=np.bool_)
    for i in range(n):
        for j in range(i + 1, n):
            out[i, j] = rect_overlap(
                state[i, 0],
                state[i, 1],
                state[i, 2],
                length[i],
                width[i],
                state[j, 0],
                state[j, 1],
                state[j, 2],
                length[j],
                width[j],
            )
    return out


def overlaps(a: np.ndarray, b: np.ndarray) -> bool:
    """Convenience wrapper: ``a``, ``b`` = (x, y, psi, length, width) -> overlap."""
    return bool(rect_overlap(*map(float, a), *map(float, b)))
