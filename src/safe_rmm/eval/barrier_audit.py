"""Audit of the robust barrier statement (:mod:`safe_rmm.control.barrier`, "What is kept"):
the barrier each CAV keeps, on the pairs and cases it chose, evaluated at the TRUE state.

:func:`safe_rmm.eval.metrics.true_min_barrier` selects the neighbours from the truth, so its
pairs and cases can differ from the controller's (a vehicle whose box allows both a crossing
lane and the ego's corridor is a crossing vehicle for the metric and a preceding one for the
controller: different ellipses). This audit instead takes, at every control tick, the
controller's own selection (neighbour, case, frame, scale, in-path hypothesis) -- the one
its applied plan was solved with: a lane change found unsafe is held and solved again with
the neighbours of the ego's own lane, and a refused *go* again as a yielder, so the first
selection of the tick is not always the kept one -- evaluates it at the true (x, y, vx, vy)
and classifies every negative value by the premise of the one-step
statement that failed at the tick before (:data:`CLASSES`, checked in this order):

* ``first``: the first tick of the episode (the spawn);
* ``new``: the pair was not selected with this case at the tick before;
* ``fallback``: the CAV was on its fallback at the tick before (no plan was kept);
* ``recovery``: the worst case over the box was already negative at the tick before, so the
  DT-CBF only asked it not to decrease;
* ``reverse``: the other vehicle, not a crossing one, moved backward along the ego's lane at
  the tick before, which ``barrier.no_reverse`` excludes for a vehicle whose reported lanes
  run the ego's way (``Neighbour.forward``);
* ``frame``: the barrier frame (the ego lane's heading) turned since the tick before;
* ``rescaled``: a lane-change rear vehicle's scale (its worst-case speed over the perceived
  box, ``Neighbour.fixed_speed``) grew since the tick before: the barrier is a wider one;
* ``tube``: the other vehicle's true position left the constant-velocity tube of the box it
  was perceived in at the tick before (premise (b): e.g. a vehicle braking hard at the edge of
  its box, the perception error not moving with it);
* ``tolerance``: none of these, and the value is within ``mpc.cbf_tol`` of 0 (an accepted
  plan may violate the nonlinear DT-CBF by that much);
* ``unexplained``: none of these: the statement itself failed.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np

from safe_rmm.control.barrier_config import CASE_NAMES, CROSSING
from safe_rmm.control.neighbours import Selection

CLASSES = (
    "first",
    "new",
    "fallback",
    "recovery",
    "reverse",
    "frame",
    "rescaled",
    "tube",
    "tolerance",
    "unexplained",
)


@dataclass(frozen=True)
class Negative:
    """One negative kept barrier: CAV ``i`` against vehicle ``j`` at ``time`` [s]."""

    seed: int
    time: float
    i: int
    j: int
    case: str
    value: float
    cls: str


class BarrierAudit:
    """Wraps ``env``'s MPC-CBF controller (its ``problem`` and ``control``) for auditing.

    ``negatives`` collects :class:`Negative` records over the episodes played with ``env``
    after :meth:`start` (one call per episode, before ``env.reset``).
    """

    def __init__(self, env) -> None:
        self.env, self.ctrl = env, env.controller
        self.negatives: list[Negative] = []
        self._problem = self.ctrl.problem
        self._control = self.ctrl.control
        self.ctrl.problem = self._problem_of
        self.ctrl.control = self._tick
        self.seed, self._prev = -1, None
        self._used: dict[int, Selection] = {}

    def start(self, seed: int) -> None:
        self.seed, self._prev = int(seed), None

    def _problem_of(self, k: int, scene, ref, sel: Selection):
        """The controller's problem for CAV ``k``; its selection ``sel`` is kept as the one
        CAV ``k`` uses this tick (the last problem made is the one solved)."""
        self._used[k] = sel
        return self._problem(k, scene, ref, sel)

    def _tick(self, scene):
        self._used = {}
        results = self._control(scene)
        world, eps, mode = (
            self.env.world,
            self.ctrl.selection_barrier().epsilon,
            self.ctrl.barrier.mode,
        )
        truth = world.truth()
        cur = {}
        for k, i in enumerate(world.cav_idx):
            sel = self._used[k]
            x = np.asarray(scene.ego[k, :4], float)
            nbs = [nb for nb in sel.neighbours if not nb.virtual]
            worst = sel.worst_values(x, eps, mode) if sel.neighbours else []
            keyed = {
                (nb.index, nb.case): float(v)
                for nb, v in zip(sel.neighbours, worst, strict=True)
                if not nb.virtual
            }
            along = {nb.index: float(sel.frame(truth[nb.index, 2:] + sel.origin)[0]) for nb in nbs}
            scale = {(nb.index, nb.case): nb.fixed_speed for nb in nbs}
            boxes = {(nb.index, nb.case): (sel, n) for n, nb in enumerate(sel.neighbours)}
            cur[int(i)] = (keyed, bool(results[k].fallback), sel.theta, along, scale, boxes)
            if nbs and not world.crashed[i]:
                self._classify(int(i), sel, nbs, x, truth, cur[int(i)])
        self._prev = cur
        return results

    def _left_tube(self, before, truth_j: np.ndarray, tol: float = 1e-6) -> bool:
        """Whether ``truth_j`` (4,) now lies outside the frame interval that the selection
        ``before`` = (selection, neighbour position) of the tick before predicted for it one
        tick (``ctrl.tick`` [s]) later (:meth:`Selection.intervals`, the controller's tube)."""
        psel, n = before
        eps, no_reverse = self.ctrl.selection_barrier().epsilon, self.ctrl.barrier.no_reverse
        lo_l, hi_l, lo_t, hi_t = psel.intervals(np.array([self.ctrl.tick]), eps, no_reverse)[n, 0]
        p_l, p_t = psel.frame(truth_j[:2])
        return not (lo_l - tol <= p_l <= hi_l + tol and lo_t - tol <= p_t <= hi_t + tol)

    def _classify(self, i, sel, nbs, x, truth, cur) -> None:
        at_truth = copy.copy(sel)
        at_truth.neighbours = [copy.copy(nb) for nb in nbs]
        for nb in at_truth.neighbours:
            nb.z = truth[nb.index].copy()
        values = at_truth.worst_values(x, (0.0,) * 4, self.ctrl.barrier.mode)
        prev = None if self._prev is None else self._prev.get(i)
        for nb, v in zip(nbs, values, strict=True):
            if v >= 0.0:
                continue
            key = (nb.index, nb.case)
            if prev is None:
                cls = "first"
            elif key not in prev[0]:
                cls = "new"
            elif prev[1]:
                cls = "fallback"
            elif prev[0][key] < 0.0:
                cls = "recovery"
            elif nb.case != CROSSING and nb.forward and prev[3].get(nb.index, 0.0) < 0.0:
                cls = "reverse"
            elif abs(prev[2] - sel.theta) > 1e-9:
                cls = "frame"
            elif nb.fixed_speed > prev[4][key] + 1e-9:
                cls = "rescaled"
            elif self._left_tube(prev[5][key], truth[nb.index]):
                cls = "tube"
            elif v >= -self.ctrl.cfg.cbf_tol:
                cls = "tolerance"
            else:
                cls = "unexplained"
            self.negatives.append(
                Negative(
                    self.seed,
                    round(float(self.env.world.time), 2),
                    i,
                    nb.index,
                    CASE_NAMES[nb.case],
                    float(v),
                    cls,
                )  # fmt: skip
            )


def audit(env, policy, seeds) -> tuple[list[Negative], int]:
    """Play ``seeds`` with ``policy`` on ``env`` (an MPC-CBF controller); (negatives,
    episodes that collided)."""
    from safe_rmm.eval.episode import run_episode

    aud, collided = BarrierAudit(env), 0
    for s in seeds:
        aud.start(int(s))
        collided += run_episode(env, policy, int(s)).collided
    return aud.negatives, collided
