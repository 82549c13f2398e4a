"""Exact search over CAV crossing orders for the order oracle (issue 16): behaviour classes.

An order (CAV indices, first first) is played as fixed intent levels (``rank[k]`` = position
of CAV k). The closed loop reads the levels only through :func:`~safe_rmm.control.order.
goes_first` (which CAV of a live crossing pair goes first; every other use is a label), so an
episode is fixed by the answers to the questions asked in it. A rollout of order A under
:func:`~safe_rmm.control.order.recording` logs every question ``(i, j, q_i, q_j)``; order B
*replays* A when every logged question gets A's answer under B's levels. By induction over the
control ticks B then asks the same questions in the same states and drives A's episode, so B's
value is A's without a rollout. This is exact, not a heuristic: B is only skipped when its
episode is provably A's.

Refusals: a level in force differs from the planned one only when a *go* was refused (the CAV
is at the yield level ``L - 1`` until its next decision), and a refused CAV is at ``L - 1``
under any order. A logged level that differs from A's plan is therefore ``L - 1`` under B too;
a logged level equal to A's plan is B's planned level, except for a refusal of the CAV that A
plans at ``L - 1`` itself, which is why B must plan that same CAV last when A refused it.

The search (:func:`search`) rolls out candidate orders in the given sequence (the seeds, then a
first-improvement pair-swap local search from the best seed, then every remaining permutation)
and skips every order some rollout already explains. When the permutations run out it is exact
(the best of all ``n!`` orders); when ``budget`` rollouts are spent first, the best found is a
lower bound (``exact`` False). The simulator cannot snapshot an episode (an environment holds
unpicklable state), so every rollout starts from the episode's start.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np

Order = tuple[int, ...]


def ranks_of(order: Order) -> list[int]:
    """Intent levels realising the crossing ``order`` (CAV indices, first first)."""
    rank = [0] * len(order)
    for pos, k in enumerate(order):
        rank[k] = pos
    return rank


@dataclass(frozen=True)
class Rollout:
    """One simulated order: its value, and what any order must answer to replay it.

    ``questions``: (m, 5) int64 rows ``(i, j, answer, i_refused, j_refused)`` (world indices;
    answer 1 when i went first; a ``*_refused`` flag marks a level in force that differed from
    the plan, i.e. the yield level); ``last``: world index of the CAV that must be planned last
    (A refused its own last CAV), or -1.
    """

    order: Order
    value: float
    questions: np.ndarray
    last: int

    @staticmethod
    def of(order: Order, value: float, log, refused, cav_idx: np.ndarray, levels: int) -> Rollout:
        """From a rollout's question ``log`` and the world indices ``refused`` of CAVs whose
        go was refused at some tick."""
        plan = dict(zip((int(c) for c in cav_idx), ranks_of(order), strict=True))
        rows = [
            (i, j, int((qi, i) < (qj, j)), int(qi != plan[i]), int(qj != plan[j]))
            for i, j, qi, qj in sorted(log)
        ]
        top = [i for i, q in plan.items() if q == levels - 1 and i in refused]
        return Rollout(
            order, value, np.array(rows, dtype=np.int64).reshape(-1, 5), top[0] if top else -1
        )

    def replayed_by(self, world_rank: np.ndarray, levels: int) -> bool:
        """True when the order with planned levels ``world_rank`` (indexed by world index)
        answers every question of this rollout alike (so drives this episode)."""
        if self.last >= 0 and world_rank[self.last] != levels - 1:
            return False
        q = self.questions
        if not len(q):
            return True
        qi = np.where(q[:, 3] == 1, levels - 1, world_rank[q[:, 0]])
        qj = np.where(q[:, 4] == 1, levels - 1, world_rank[q[:, 1]])
        first = (qi < qj) | ((qi == qj) & (q[:, 0] < q[:, 1]))
        return bool(np.all(first == (q[:, 2] == 1)))


@dataclass
class Result:
    """The best order, its value, and the search's effort: rollouts simulated, orders
    covered (simulated or replaying one), whether all ``n!`` were covered, seconds."""

    order: Order
    value: float
    rollouts: int
    covered: int
    exact: bool
    seconds: float


def search(
    n: int,
    simulate: Callable[[Order], Rollout],
    world_of: np.ndarray,
    levels: int,
    budget: int,
    seeds: Iterable[Order] = (),
    local: bool = True,
    sweep: bool = True,
) -> Result:
    """Best crossing order of ``n`` CAVs (see the module doc).

    Args:
        simulate: rolls one order out (a :class:`Rollout`; value -inf when a CAV collided).
        world_of: (n,) world index of each CAV.
        levels: ``planner.intent_levels`` (>= n).
        budget: most rollouts.
        seeds: orders tried first; local: run the pair-swap local search before the sweep;
        sweep: go on over every permutation (False: stop after the local search, ``exact``
        then says whether the orders it covered happen to be all of them).
    """
    t0 = time.perf_counter()
    runs: list[Rollout] = []
    known: dict[Order, float] = {}
    n_world = int(np.max(world_of)) + 1

    def value(order: Order) -> float | None:
        """The order's value (from a rollout it replays, or a new one); None past the budget."""
        if order in known:
            return known[order]
        wr = np.zeros(n_world, dtype=np.int64)
        wr[world_of] = ranks_of(order)
        for r in runs:
            if r.replayed_by(wr, levels):
                known[order] = r.value
                return r.value
        if len(runs) >= budget:
            return None
        run = simulate(order)
        runs.append(run)
        known[order] = run.value
        return run.value

    best, best_v = tuple(range(n)), -math.inf
    for order in (tuple(range(n)), *seeds):
        v = value(tuple(order))
        if v is not None and v > best_v:
            best, best_v = tuple(order), v
    improved = local
    while improved:
        improved = False
        for a, b in itertools.combinations(range(n), 2):
            cand = list(best)
            cand[a], cand[b] = cand[b], cand[a]
            v = value(tuple(cand))
            if v is None:
                break
            if v > best_v:
                best, best_v, improved = tuple(cand), v, True
                break
    exact = sweep
    for order in itertools.permutations(range(n)) if sweep else ():
        v = value(order)
        if v is None:
            exact = False
            break
        if v > best_v:
            best, best_v = order, v
    exact = exact or len(known) == math.factorial(n)
    return Result(best, best_v, len(runs), len(known), exact, time.perf_counter() - t0)
