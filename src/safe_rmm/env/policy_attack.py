"""The search of the policy adversary (noise model ``adv_policy``): the perception error inside
the box that moves a policy's action distribution farthest from the clean one.

For each CAV k, over the errors e_k (n, 4) on the other vehicles' (x, y [m], vx, vy [m/s]) with
|e| <= b per component (the ego row stays zero), maximise

    KL( pi(. | o_k(0)) || pi(. | o_k(e_k)) ),

where o_k(e) is the observation (features and action mask) CAV k is handed when it perceives
truth + e, and pi the attacked policy as seen through its :class:`Probe`. The observation is
numba code and the masks are discrete, so the search is gradient-free and exact in what it
scores (every candidate is the real observation of a real perceived state):

1. the clean state (e = 0, KL 0) is the incumbent;
2. ``vertices`` random vertices of the box (independent signs per vehicle and component, drawn
   from the noise stream: seeded, so an episode is reproducible);
3. ``sweeps`` passes of greedy refinement with the rest of the incumbent held: for each other
   vehicle in turn, no error and the 16 vertices of its own box (one move that can bring a
   vehicle nearer and make it seem faster at once, so that it takes another's observed slot),
   then for each (vehicle, component) in order the values 0, -b and +b.

A candidate replaces a CAV's incumbent only when its KL is strictly larger -- except the 0 of
a coordinate, which replaces it when the KL is at least as large: a component the policy does
not react to is not perturbed (the adversary attacks the policy, not, by chance, the
controller). So the result is never worse than the clean state or any point tried, and a policy
that ignores its observation keeps the zero error (the search then does nothing harmful). All
CAVs are searched at once: row k of the error only changes CAV k's observation, so one
evaluation scores one candidate of every CAV. Evaluations per decision, for n vehicles:
``1 + vertices + sweeps * (17 + 12) * n`` at most (each CAV's own row is skipped within the
batch; a candidate equal to every incumbent is not evaluated).

It is a local search: a perturbation that needs two vehicles moved together (one away from an
observed slot, another into it) can be missed; on the highway, against a probe that follows the
nearest vehicle's speed, about 1 in 20 (decision, CAV) pairs had a better point among 100
random ones (tests/env/test_policy_attack.py checks 90 % against 30).

Over the robust MPC the controller's action masks are about half of the search's time;
``noise.adv_policy_masks = "clean"`` scores the candidates with the clean percept's masks
instead (:func:`attack_policy`), a search through the features only.

A deterministic policy (one-hot probabilities) is attacked on "does the chosen action change":
the KL of a changed action is ``-log(FLOOR)``, of an unchanged one 0.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

FLOOR = 1e-9  # probabilities are clipped below at this before the log (masked actions)

View = Callable[[np.ndarray, bool], tuple[np.ndarray, np.ndarray]]
"""An error (n_cav, n, 4) and whether the controller's masks are wanted -> the observations it
gives: features (n_cav, F), masks (n_cav, A) (without the controller: the planner's masks)."""


class Probe(Protocol):
    """The attacked policy: action probabilities (B, A) of observations ``features`` (B, F)
    with ``masks`` (B, A) (a deterministic policy: one-hot rows)."""

    def __call__(self, features: np.ndarray, masks: np.ndarray) -> np.ndarray: ...


class NoProbeError(RuntimeError):
    """``adv_policy`` was asked for an error without a policy to attack."""


@dataclass(frozen=True)
class Search:
    """The search's budget: box half-width ``bound`` [m, m/s], ``vertices`` random vertices,
    ``sweeps`` coordinate passes."""

    bound: float
    vertices: int = 8
    sweeps: int = 1


@dataclass(frozen=True)
class Attack:
    """The chosen ``error`` (n_cav, n, 4), its ``kl`` (n_cav,) from the clean distribution and
    the number of ``evaluations`` (calls of the policy) it took."""

    error: np.ndarray
    kl: np.ndarray
    evaluations: int


def kl(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """KL(p || q) per row of (B, A) probabilities [nats]; q clipped below at :data:`FLOOR`."""
    p = np.asarray(p, dtype=float)
    q = np.maximum(np.asarray(q, dtype=float), FLOOR)
    terms = np.where(p > 0.0, p * (np.log(np.maximum(p, FLOOR)) - np.log(q)), 0.0)
    return terms.sum(axis=1)


def worst_error(
    probs_of: Callable[[np.ndarray], np.ndarray],
    free: np.ndarray,
    search: Search,
    rng: np.random.Generator,
) -> Attack:
    """The search of the module doc.

    Args:
        probs_of: an error (n_cav, n, 4) -> the policy's probabilities (n_cav, A) of each CAV.
        free: (n_cav, n) 1 where CAV k may perturb vehicle j (0 on its own row and for CAVs
            that are done).
        search: the budget.
        rng: the noise stream (the random vertices).
    """
    free = np.asarray(free, dtype=float)
    n_cav, n = free.shape
    inc = _Incumbent(probs_of, np.zeros((n_cav, n, 4)))
    b = search.bound
    if b == 0.0 or not free.any():
        return inc.attack()
    for _ in range(search.vertices):
        inc.consider(rng.choice([-b, b], size=(n_cav, n, 4)) * free[..., None])
    others = np.flatnonzero(free.any(axis=0))
    for _ in range(search.sweeps):
        for j in others:  # a whole vehicle at once: can reorder the observed neighbours
            for corner in _CORNERS:
                cand = inc.error.copy()
                cand[:, j] = b * corner * free[:, j, None]
                inc.consider(cand, ties=not corner.any())
        for j in others:
            for c in range(4):
                for value in (0.0, -b, b):
                    cand = inc.error.copy()
                    cand[:, j, c] = value * free[:, j]
                    inc.consider(cand, ties=value == 0.0)
    return inc.attack()


def attack_policy(
    probe: Probe,
    view: View,
    free: np.ndarray,
    search: Search,
    rng: np.random.Generator,
    exact_masks: bool = False,
) -> Attack:
    """:func:`worst_error` against ``probe`` through the candidates' observations ``view``.

    With ``exact_masks`` every candidate is scored with its own action masks, the controller's
    included (for the robust MPC about 85 % of the search's time). Without, candidates are
    scored with the masks of the clean percept (computed once): the search moves the policy
    through its features only, and the returned KL is that of the chosen error with its own
    masks (what the policy is then handed; one evaluation more). ``free`` and ``rng`` as in
    :func:`worst_error`.
    """
    if exact_masks:
        return worst_error(lambda e: probe(*view(e, True)), free, search, rng)
    zero = np.zeros(np.shape(free) + (4,))
    feats, masks = view(zero, True)
    found = worst_error(lambda e: probe(view(e, False)[0], masks), free, search, rng)
    if not found.error.any():
        return found
    got = kl(probe(feats, masks), probe(*view(found.error, True)))
    return Attack(found.error, got, found.evaluations + 1)


# (17, 4): no error, then the 16 vertices of one vehicle's box (signs of x, y, vx, vy)
_CORNERS = np.array(
    [[0.0] * 4] + [[1.0 - 2.0 * ((k >> c) & 1) for c in range(4)] for k in range(16)]
)


class _Incumbent:
    """The best error found so far per CAV and its KL from the clean distribution."""

    def __init__(self, probs_of: Callable[[np.ndarray], np.ndarray], zero: np.ndarray) -> None:
        self.probs_of, self.error = probs_of, zero
        self.clean = probs_of(zero)
        self.kl, self.evaluations = np.zeros(len(zero)), 1

    def consider(self, cand: np.ndarray, ties: bool = False) -> None:
        """Score ``cand`` (n_cav, n, 4); keep its rows that beat the incumbent's KL strictly
        (``ties``: or equal it, for a candidate that perturbs less)."""
        if np.array_equal(cand, self.error):
            return
        got = kl(self.clean, self.probs_of(cand))
        self.evaluations += 1
        better = got >= self.kl if ties else got > self.kl
        self.error = np.where(better[:, None, None], cand, self.error)
        self.kl = np.where(better, got, self.kl)

    def attack(self) -> Attack:
        return Attack(self.error, self.kl, self.evaluations)
