"""The CAV-CAV crossing order under ``planner.action_set = "coordinated"``.

Each CAV's high-level action carries a right-of-way *intent* for its next conflict, a level
``q`` in ``0 .. L-1`` (``L = planner.intent_levels``; ``0`` is *go*, ``L-1`` is *yield*), sent
to every CAV over V2V. Every CAV turns the shared levels into the same pairwise order:

    CAV i crosses before CAV j  <=>  (q_i, i) < (q_j, j)   (lexicographic; i, j world indices)

so the more urgent level goes first and equal levels fall back on the paper's rule (the lower
world index goes first). The key ``(q, index)`` is a strict total order on the CAVs: for two
distinct CAVs exactly one goes first, whatever the levels, and every CAV computes the same
answer from the same messages. The commitment bit (:func:`~safe_rmm.control.commitment.
committed_lanes`) still overrides it, as it overrides the index rule: a CAV that can no longer
stop before the conflict goes first. HDVs are outside the order: every constraint against an
HDV stays as it is, and HDVs never yield.

With all levels equal (e.g. every CAV on ``go``) the order is the index rule, so a policy that
never yields drives exactly as under ``paper``.

A *go* is certified by the robust CBFs of the CAV that claims it (:func:`gained`,
:mod:`safe_rmm.control.mpc`): when the level lets CAV k go before a CAV j that the index rule
would let go first, k drops its crossing constraint on j only if k's worst-case crossing barrier
on j is non-negative now and k's problem without it solves; otherwise the go is *refused*:
k is constrained as a yielder (level ``L-1``) this tick, ``infos[a]["controller"]["intent"]`` is
``"refused"``, and its shared level stays ``L-1`` until its next decision. A refusal only adds
constraints (j still yields to k this tick), so the two never both go first.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np

GO = 0
_LOGS: list[set[tuple[int, int, int, int]]] = []


@contextmanager
def recording() -> Iterator[set[tuple[int, int, int, int]]]:
    """Log every order question that :func:`goes_first` answers from levels while active: a
    set of ``(i, j, level_i, level_j)`` (world indices, the levels in force). The order enters
    the closed loop only through these answers (the rest of the controller reads the levels
    for labels), so two level assignments that answer every logged question alike drive the
    same episode (:mod:`safe_rmm.baselines.order_search`). Nests; the innermost log records."""
    log: set[tuple[int, int, int, int]] = set()
    _LOGS.append(log)
    try:
        yield log
    finally:
        _LOGS.pop()


def ranks(n: int, cav_idx: np.ndarray, levels: np.ndarray) -> np.ndarray:
    """(n,) int64 level of every world vehicle: CAV ``cav_idx[k]`` gets ``levels[k]``, HDVs 0
    (never read: the order is between CAVs only)."""
    out = np.zeros(n, dtype=np.int64)
    out[np.asarray(cav_idx)] = np.asarray(levels, dtype=np.int64)
    return out


def goes_first(i: int, j: int, rank: np.ndarray | None) -> bool:
    """True when CAV ``i`` crosses before CAV ``j`` (world indices; ``rank`` from
    :func:`ranks`, None: the index rule)."""
    if rank is None:
        return i < j
    if _LOGS:
        _LOGS[-1].add((i, j, int(rank[i]), int(rank[j])))
    return _before(i, j, rank)


def _before(i: int, j: int, rank: np.ndarray) -> bool:
    return (int(rank[i]), i) < (int(rank[j]), j)


def as_yielder(rank: np.ndarray, i: int, levels: int) -> np.ndarray:
    """``rank`` with CAV ``i`` (world index) moved to the yield level ``levels - 1``."""
    out = rank.copy()
    out[i] = levels - 1
    return out


def may_gain(rank: np.ndarray, i: int, cav_idx: np.ndarray) -> bool:
    """True when the levels let CAV ``i`` go before some lower-index CAV (the only case that
    needs certifying: everywhere else the order is the index rule's or yields more)."""
    return any(j < i and _before(i, int(j), rank) for j in cav_idx)


def gained(index_sel, go_sel) -> list[int]:
    """Positions in ``index_sel.neighbours`` of the crossing neighbours that the index rule
    constrains and the go order drops (the CAVs the ego now goes before)."""
    from safe_rmm.control.barrier_config import CROSSING

    kept = {nb.index for nb in go_sel.neighbours}
    return [
        n
        for n, nb in enumerate(index_sel.neighbours)
        if nb.case == CROSSING and nb.index >= 0 and nb.index not in kept
    ]
