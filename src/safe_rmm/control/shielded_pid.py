"""MCP's low level: PID tracking filtered by the CBF shield (:mod:`safe_rmm.control.shield`),
maximum braking in lane when the shield is infeasible, and MCP's masking of the behaviours
whose shield QP is infeasible (:func:`shield_mask`)."""

from __future__ import annotations

import numpy as np

from safe_rmm.control.actions import CHANGE_LANE_LEFT, CHANGE_LANE_RIGHT
from safe_rmm.control.base import Controller, ControlResult, Scene
from safe_rmm.control.pid import PidConfig, PidController
from safe_rmm.control.shield import CbfShield
from safe_rmm.control.shield_config import ShieldConfig


class ShieldedPid(Controller):
    """MCP's low level: PID tracking, filtered by :class:`CbfShield`; max braking if infeasible."""

    name = "shielded_pid"

    def __init__(self, shield: ShieldConfig | None = None, pid: PidConfig | None = None) -> None:
        self.pid = PidController(pid)
        self.shield = CbfShield(shield)

    def reset(self, n_agents: int, seed: int | None = None) -> None:
        self.pid.reset(n_agents, seed)
        self.shield.reset()

    def control(self, scene: Scene) -> list[ControlResult]:
        out = []
        for k, res in enumerate(self.pid.control(scene)):
            u, ok = self.shield.certify(scene, k, res.u)
            info = {**res.info, **{f"shield_{n}": v for n, v in self.shield.last.items()}}
            if scene.intent is not None:
                info["intent"] = self._intent(scene, k)
            if not ok:
                u = np.array([scene.vehicle.a_min, res.u[1]])
            self.pid.applied(k, float(u[0]))
            out.append(
                ControlResult(
                    u, "ok" if ok else "infeasible", not ok, self.shield.last["solve_time"], info
                )
            )
        return out

    def _intent(self, scene: Scene, k: int) -> str:
        """CAV ``k``'s intent outcome after its :meth:`CbfShield.certify`: ``"refused"`` when a
        *go* that reorders the paper's rule met a CAV that cannot yield in the worst case, else
        ``"go"`` / ``"yield"`` by its level."""
        if self.shield.refused:
            return "refused"
        assert scene.intent is not None  # called under the coordinated set only
        return "yield" if scene.intent[k] == scene.intent_levels - 1 else "go"

    def action_mask(self, scene: Scene, k: int, base_mask: np.ndarray) -> np.ndarray:
        """The MCP action masking: see :func:`shield_mask`."""
        return shield_mask(self.shield, scene, k, base_mask)


def shield_mask(shield: CbfShield, scene: Scene, k: int, base_mask: np.ndarray) -> np.ndarray:
    """``base_mask`` (n_actions,) int8 minus the behaviours whose shield QP is infeasible.

    Behaviours: keep lane (every throttle action; the shield may always brake fully, so the
    throttle level does not change feasibility), change left / right (reference = the target
    lane, braking limited to ``lc_decel``, as MCP bounds each behaviour's acceleration range,
    and the barriers on the target lane must hold now: the change starts from a safe gap).
    When no behaviour is feasible the lane-keeping actions stay (the fallback brakes in lane).
    """
    base = np.asarray(base_mask, dtype=np.int8)
    mask, ln = base.copy(), scene.road.lanes[int(scene.ego_lane[k])]
    for act, target in ((CHANGE_LANE_LEFT, ln.left), (CHANGE_LANE_RIGHT, ln.right)):
        if mask[act] and (
            target < 0
            or not shield.feasible(scene, k, target, -shield.cfg.lc_decel)
            or shield.h_enter < 0.0
        ):
            mask[act] = 0
    changes = mask[CHANGE_LANE_LEFT] or mask[CHANGE_LANE_RIGHT]
    if changes and not shield.feasible(scene, k, int(scene.ego_lane[k])):
        keep = np.ones(len(mask), dtype=bool)
        keep[[CHANGE_LANE_LEFT, CHANGE_LANE_RIGHT]] = False
        mask[keep] = 0  # only the feasible lane change(s) remain
    return mask
