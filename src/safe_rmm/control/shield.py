"""CBF safety shield on the PID command: the low level of MCP (docs/algorithm-notes.md §3.1).

For CAV k, once per tick, a QP filter over (a [m/s^2], phi [rad], one slack per barrier)::

    min 1/2 w_a (a - a_cmd)^2 + 1/2 w_phi (phi - phi_cmd)^2 + sum_i rho_i (zeta_i + zeta_i^2 / 2)
    s.t. dh_i/dt + eta h_i >= -zeta_i,  0 <= zeta_i <= zeta_max_i,  a, phi within their limits

set up once with OSQP (fixed sparsity), only its data updated. Lane barriers are MCP's
``h = gap - SD``, ``SD = tau v_b + kappa (v_b^2 - v_f^2) / (2 b) + d0`` (bumper gap, back vehicle
b, front f, b = |a_min|); along a lane ds_e/dt = v cos(e_psi) - k_phi phi, ``k_phi = v^2 t_s
sin(e_psi) / L`` (steering enters as in the notes' L_g h = [.., v sin psi]; the QP may move phi by
at most ``steer_band`` from the PID's, as MCP bounds beta: unbounded, turning the car away from
the lane is the cheapest way to slow ds/dt and drives it off the road). The front vehicle's
acceleration is not perceived: ``lead_accel`` (default 0). Barriers, from PERCEIVED states only:

* own lane (and any lane the body still overlaps): front hard, rear soft (no bound; braking is
  the wrong answer to a vehicle closing from behind); the lane being entered: both hard;
* conflict points (``Road.conflicts_of``) with vehicle j: *yield*, stop before the point,
  ``h = (d_e - c_e) - SD(v, 0)``; or *go first*, ``h = d_j - v_j ((d_e + c_e) / v + tau) - d0c``
  (j must not arrive before the ego clears, dh/dt = v_j (d_e + c_e) a / v^2). Against an HDV
  (never assumed to yield) the ego goes first if that barrier holds or it can no longer stop;
  between CAVs an order both agree on (:meth:`CbfShield._priority`) decides who yields.
  Under the coordinated action set (``Scene.intent``, :mod:`safe_rmm.control.order`) the shared
  intent level ranks right after commitment; a *go* that reorders that rule is certified by the
  other CAV's yield barrier in the worst case of its box (it can still stop before the point)
  and otherwise refused (the CAV yields this tick, ``info["intent"] = "refused"``). The other
  CAV computes the same order from the same messages and yields, so a refusal only adds a
  constraint: the two never both go first.
* other CAVs are placed longitudinally from perception, laterally (lane, reference offset) from
  their shared plan (V2V). The controller around it and MCP's masking of infeasible
  behaviours are in :mod:`safe_rmm.control.shielded_pid`.

Robust variant (``robust=True``): every perceived state lies within ``error_bound`` (inf-norm on
x, y, vx, vy); each barrier takes the exact worst vertex (it is monotone in the other vehicle's
along-lane position and speed): front vehicles closer and slower, rear and crossing ones closer
and faster, by ``eps (|cos h| + |sin h|)``, and an HDV counts on every lane its box can reach.
Deviations from MCP's CARLA values: ``kappa = 1`` (with kappa < 1, h >= 0 is not control invariant
behind a stopped obstacle above v = tau b / (1 - kappa): 3.9 m/s for 0.4) and d0 is a bumper gap.

This module filters the command (:class:`CbfShield`); the parameters are in
:mod:`~safe_rmm.control.shield_config`, the QP and its row record in
:mod:`~safe_rmm.control.shield_qp`, the barrier rows in :mod:`~safe_rmm.control.shield_rows`.
"""

from __future__ import annotations

import time

import numpy as np

from safe_rmm.control.base import Scene
from safe_rmm.control.shield_config import ShieldConfig
from safe_rmm.control.shield_qp import NO_ROW, FilterQp
from safe_rmm.control.shield_rows import ShieldRows


class CbfShield(ShieldRows):
    """``certify(scene, k, command) -> (command, ok)`` for CAV ``k`` (safe-control-gym style)."""

    def __init__(self, cfg: ShieldConfig | None = None) -> None:
        self.cfg = cfg or ShieldConfig()
        self.qp = FilterQp(self.cfg.max_rows, self.cfg)
        self.last: dict = {}
        self.refused = False  # set by rows(): a go of the shared intents was refused

    def reset(self) -> None:
        """A fresh OSQP workspace, so no warm start crosses from one episode to the next."""
        self.qp = FilterQp(self.cfg.max_rows, self.cfg)
        self.last = {}

    def certify(
        self, scene: Scene, k: int, command, lane: int | None = None, a_floor: float | None = None
    ) -> tuple[np.ndarray, bool]:
        """Filter ``command`` (a, phi) of CAV ``k`` for reference ``lane`` (default: its own),
        with the acceleration bounded below by ``a_floor`` (default: a_min) [m/s^2].

        Returns the safe command (the input when no barrier is active) and whether the QP had a
        clean optimum; on failure the input command comes back with ``ok = False``.
        """
        t0 = time.perf_counter()
        rows = self.rows(scene, k, scene.refs[k].lane if lane is None else lane)
        rows.sort(key=lambda r: (r.zeta_max > self.cfg.slack_max, r.h))  # hard first, lowest h
        vc, band = scene.vehicle, self.cfg.steer_band
        cmd = np.clip(
            np.asarray(command, float), [vc.a_min, -vc.steer_max], [vc.a_max, vc.steer_max]
        )
        lo = [
            vc.a_min if a_floor is None else max(a_floor, vc.a_min),
            max(cmd[1] - band, -vc.steer_max),
        ]
        hi = [vc.a_max, min(cmd[1] + band, vc.steer_max)]
        cmd[0] = max(cmd[0], lo[0])
        u, ok, status = self.qp.solve(rows, cmd, lo, hi)
        worst = min(rows, key=lambda r: r.h, default=NO_ROW)
        self.last = {
            "status": status,
            "n_barriers": len(rows),
            "h_min": float(worst.h),
            "critical": worst.tag,
            "solve_time": time.perf_counter() - t0,
            "engaged": bool(ok and np.abs(u - cmd).max() > 1e-3),
        }
        return u, ok

    def feasible(self, scene: Scene, k: int, lane: int, a_floor: float | None = None) -> bool:
        """Whether CAV ``k``'s shield problem for reference ``lane`` has a solution."""
        return self.certify(scene, k, (0.0, 0.0), lane, a_floor)[1]
