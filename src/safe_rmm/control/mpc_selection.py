"""The robust MPC's neighbour selection and what it decides before any QP (paper IV-B).

:class:`MpcSelection` gives an MPC-CBF controller (:class:`~safe_rmm.control.mpc_base.
MpcCbfBase`) the constrained neighbours of every CAV (:func:`~safe_rmm.control.neighbours.
select` on the perceived states, with the CAVs' shared commit bits and, under the coordinated
action set, the intent order), and three decisions made on them alone:

* :meth:`~MpcSelection.target_lane_unsafe`: a target-lane vehicle is already inside its
  worst-case ellipse, so a lane change must wait (the controller holds it);
* :meth:`~MpcSelection.action_mask`: so that a policy is not offered a change that could only
  wait, the lane changes whose target lane fails that check now are removed, as MCP's shield
  removes the changes it cannot start. A held change is costly beyond the wait: the CAV is
  reported on the target lane (V2V) from the moment it asks, so the vehicles there must keep
  clear of it;
* :meth:`~MpcSelection.certify`: under the coordinated action set (``Scene.intent``) the CAV-CAV
  crossing order comes from the shared intents, and a *go* that reorders the index rule is
  certified here (:mod:`safe_rmm.control.order`): refused, the CAV is solved again as a yielder
  and its info says ``intent = "refused"``.

The non-robust ``mpc`` (``MpcConfig(robust=False)``) selects with epsilon = 0
(:meth:`~MpcSelection.selection_barrier`).
"""

from __future__ import annotations

import numpy as np

from safe_rmm.control.actions import CHANGE_LANE_LEFT, CHANGE_LANE_RIGHT
from safe_rmm.control.barrier_config import LANE_FRONT, LANE_REAR, BarrierConfig
from safe_rmm.control.base import Controller, Scene
from safe_rmm.control.clear_bits import clear_gaps, clear_lanes
from safe_rmm.control.commitment import committed_lanes
from safe_rmm.control.mpc_model import MpcConfig, ProblemData
from safe_rmm.control.neighbours import Selection, select
from safe_rmm.control.order import gained, may_gain, ranks
from safe_rmm.control.selection_inputs import ON_CENTRE, EgoView, Seen, SelectContext
from safe_rmm.sim.road import project_points


class MpcSelection(Controller):
    """The selection methods of an MPC-CBF controller (:class:`~safe_rmm.control.mpc_base.
    MpcCbfBase`, which sets ``barrier`` and ``cfg``)."""

    barrier: BarrierConfig
    cfg: MpcConfig
    _told: tuple[Scene, dict[int, tuple[int, frozenset[int]]]] | None = None

    def commits(self, scene: Scene) -> dict[int, frozenset[int]]:
        """World index of every CAV -> the lanes it is committed to cross (its V2V bit)."""
        bc, vc = self.barrier, scene.vehicle
        return {
            int(i): committed_lanes(
                scene.road,
                int(scene.ego_lane[k]),
                float(scene.ego_s[k]),
                float(scene.ego[k, 3]),
                bc,
                vc,
            )
            for k, i in enumerate(scene.ego_index)
        }

    @staticmethod
    def priority(scene: Scene) -> np.ndarray | None:
        """(n,) intent levels of the CAV order (:mod:`~safe_rmm.control.order`), or None."""
        if scene.intent is None:
            return None
        return ranks(len(scene.kind), scene.ego_index, scene.intent)

    def selections(
        self,
        scene: Scene,
        only: int | None = None,
        changing: bool | None = None,
        commits: dict[int, frozenset[int]] | None = None,
        rank=False,
    ):
        """Constrained neighbours of every CAV (or of CAV ``only``): perceived states, shared
        commit bits (computed here unless given); ``changing`` overrides whether a lane change
        is under way; ``rank`` the CAV order's levels (False: the scene's, None: the index
        rule)."""
        bc, vc = self.selection_barrier(), scene.vehicle
        commits = self.commits(scene) if commits is None else commits
        rank = self.priority(scene) if rank is False else rank
        ctx = SelectContext(scene.road, bc, vc)
        told = self.told(scene) if bc.clear_bits else None
        out = [
            select(
                EgoView(
                    scene.ego[k],
                    int(i),
                    int(scene.ego_lane[k]),
                    float(scene.ego_s[k]),
                    float(scene.ego_d[k]),
                    self.changing(scene, k) if changing is None else changing,
                ),
                Seen(
                    scene.others[k],
                    scene.kind,
                    commits,
                    scene.lane_reports,
                    rank,
                    None if told is None else self.gaps(scene, k, told),
                ),
                ctx,
            )
            for k, i in enumerate(scene.ego_index)
            if only is None or k == only
        ]
        return out[0] if only is not None else out

    def told(self, scene: Scene) -> dict[int, tuple[int, frozenset[int]]]:
        """:meth:`clear_bits` of ``scene``, made once per scene: a CAV selected again in the
        same tick (a held lane change, a refused *go*, the certification) reads the same bits."""
        made = self._told  # holds the scene, so no other can take its id
        if made is None or made[0] is not scene:
            made = self._told = (scene, self.clear_bits(scene))
        return made[1]

    def clear_bits(self, scene: Scene) -> dict[int, tuple[int, frozenset[int]]]:
        """World index of every CAV -> its lane and the lanes of the other CAVs whose path it
        is clear of (its V2V bits, :func:`~safe_rmm.control.clear_bits.clear_lanes`)."""
        lanes = {int(x) for x in scene.ego_lane}
        return {
            int(i): (
                int(scene.ego_lane[k]),
                clear_lanes(
                    scene.road, int(scene.ego_lane[k]), float(scene.ego_s[k]), lanes, self.barrier
                ),
            )
            for k, i in enumerate(scene.ego_index)
        }

    def gaps(self, scene: Scene, k: int, told: dict) -> np.ndarray:
        """(n, 3) the arcs left out of the other CAVs' bands for CAV ``k`` (``told``:
        :meth:`clear_bits`)."""
        told = {j: v for j, v in told.items() if j != int(scene.ego_index[k])}
        lane = int(scene.ego_lane[k])
        return clear_gaps(scene.road, lane, told, len(scene.kind), self.barrier)

    @staticmethod
    def changing(scene: Scene, k: int, offset: float = ON_CENTRE) -> bool:
        """A lane change is under way (planner) or the CAV is still off its lane centre."""
        return scene.refs[k].d0 != 0.0 or abs(float(scene.ego_d[k])) > offset

    def certify(
        self, k: int, scene: Scene, sel: Selection, commits: dict[int, frozenset[int]], us, rank
    ) -> str | None:
        """CAV ``k``'s intent outcome (:mod:`~safe_rmm.control.order`): None under the index
        rule; ``"go"`` / ``"yield"`` by its level; ``"refused"`` for a *go* that reorders the
        index rule while its worst-case crossing barrier on a CAV it would pass is negative
        now, or while its problem with the go order fails (``us`` None)."""
        if rank is None:
            return None
        i = int(scene.ego_index[k])
        label = "yield" if rank[i] == scene.intent_levels - 1 else "go"
        if not may_gain(rank, i, scene.ego_index):
            return label
        by_index = self.selections(scene, k, commits=commits, rank=None)
        lost = gained(by_index, sel)
        if not lost:
            return label
        if us is None:
            return "refused"
        vals = by_index.worst_values(
            np.asarray(scene.ego[k, :4], float), self.selection_barrier().epsilon, self.barrier.mode
        )
        return label if vals[lost].min() >= 0.0 else "refused"

    def action_mask(self, scene: Scene, k: int, base_mask: np.ndarray) -> np.ndarray:
        """``base_mask`` minus the lane changes this controller would hold at once: those whose
        target lane has a vehicle inside its worst-case ellipse now (:meth:`target_lane_unsafe`
        on the neighbours the change would have). Such a change cannot start, and while it
        waits the CAV is reported on the target lane, which makes the vehicles there brake."""
        mask = np.asarray(base_mask, dtype=np.int8).copy()
        lane = scene.road.lanes[int(scene.ego_lane[k])]
        xy = np.asarray(scene.ego[k, :2], dtype=float)[None, :]
        commits = None
        for act, target in ((CHANGE_LANE_LEFT, lane.left), (CHANGE_LANE_RIGHT, lane.right)):
            if not mask[act] or target < 0:
                continue
            commits = self.commits(scene) if commits is None else commits
            tl = scene.road.lanes[target]
            s_t, d_t, _ = project_points(xy, tl.points, tl.cum_s)
            sel = self.change_selection(scene, k, target, float(s_t[0]), float(d_t[0]), commits)
            if self.target_lane_unsafe(scene, k, sel):
                mask[act] = 0
        return mask

    def change_selection(
        self,
        scene: Scene,
        k: int,
        target: int,
        s_t: float,
        d_t: float,
        commits: dict[int, frozenset[int]],
    ) -> Selection:
        """The constrained neighbours CAV ``k`` would have if it started a change to lane
        ``target`` now (at arc length ``s_t`` and offset ``d_t`` [m] on it)."""
        return select(
            EgoView(scene.ego[k], int(scene.ego_index[k]), target, s_t, d_t, True),
            Seen(scene.others[k], scene.kind, commits, scene.lane_reports),
            SelectContext(scene.road, self.selection_barrier(), scene.vehicle),
        )

    def selection_barrier(self) -> BarrierConfig:
        """The barrier config of the neighbour selection: epsilon 0 for the non-robust MPC."""
        if self.cfg.robust:
            return self.barrier
        return self.barrier.model_copy(update={"epsilon": (0.0, 0.0, 0.0, 0.0)})

    def target_lane_unsafe(
        self, scene: Scene, k: int, sel: Selection, pd: ProblemData | None = None
    ) -> bool:
        """True when a target-lane vehicle is already inside its (worst-case) ellipse now.

        The DT-CBF only asks a negative barrier to recover, which lets a lane change start
        beside a vehicle; such a change must wait until the gap is safe. The worst case is
        always over the robust box (also for the non-robust controller); ``pd`` (prepared from
        ``sel`` with that box) provides the values without recomputing them.
        """
        lc = [n for n, nb in enumerate(sel.neighbours) if nb.case in (LANE_FRONT, LANE_REAR)]
        if not lc:
            return False
        if pd is not None and self.cfg.robust and pd.b0 is not None:
            vals = pd.b0
        else:
            vals = sel.worst_values(
                np.asarray(scene.ego[k, :4], float), self.barrier.epsilon, self.barrier.mode
            )
        return bool(vals[lc].min() < 0.0)
