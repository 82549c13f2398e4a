"""The speed-dependent ellipse barrier (paper Eq. safety), its Lie derivatives and robust forms.

For ego state ``x_i = (x, y, psi, v)`` and another vehicle's position ``p_j``, in the frame of the
ego's *lane direction* ``theta`` at the current tick (long = along the lane, lat = to its left):

    r = R(-theta) (p_i - p_j)                      # (r_long, r_lat) [m]
    b = r_long^2 / (a s)^2 + r_lat^2 / (b s)^2 - 1,   s = v_scale + v0  [m/s]

where ``v_scale`` is the ego speed ``v`` (paper) -- or, for the *rear* vehicle of a lane change,
the follower's own speed (it is the follower's headway that must be kept, and the ego must not be
able to "satisfy" it by braking in front of a faster car).

The cases, their ellipse weights and the proof that ``b >= 0`` excludes overlap of the bodies
are :mod:`safe_rmm.control.barrier_config`.

Robustness: the measurement is ``z_hat = z + w``, ``|w|_inf <= eps`` on (x, y, vx, vy). With a
constant-velocity prediction the true other position at time ``t`` lies, per frame axis, in an
interval ``[lo, hi]`` (see :mod:`safe_rmm.control.neighbours`). Since ``b`` is separable and
monotone in each ``|r_c|``, its minimum over the box is exact at the point of the interval
nearest to the ego ("vertex" mode: the worst vertex, clipped where the interval straddles the
ego); "lipschitz" mode subtracts a gradient bound times the half-width instead.

Braking: the ellipse alone is not a control-invariant set under the braking limit. At its
boundary, braking at ``a_min`` raises ``b`` only as fast as a closing speed of ``a |a_min|``
(about 6 m/s for case i) lowers it, and a leader that brakes makes it worse. So vehicles ahead on
the ego's way (case i, the front of case ii, virtual stops) also get a *stopping-distance
barrier* (``stopping``, mode ``STOP``):

    h = (W - r_long - tau v - v^2 / (2 beta)) / scale,   W = min_j (lo_j + u_j^2 / (2 B)) - d0

``lo_j`` is the nearest frame position of vehicle j's box now and ``u_j >= 0`` its lowest
speed along the frame. ``B = |a_min|`` is the hardest braking any vehicle can do, so
``lo_j + u_j^2/(2B)`` lower-bounds j's true stopping point. That point never moves backward,
whatever j does (it cannot reverse or brake harder than ``B``). So ``W`` is a fixed wall over
the horizon, exact and robust, with no constant-velocity assumption. ``d0`` is the body length
plus ``stop_margin``.

``h >= 0`` says that the ego, braking at ``beta <= B`` after a delay ``tau`` (actuator lag and
jerk limit), stops before the wall. Since ``beta <= B``, the gap to a braking leader is concave
in time until the leader stops, so it is smallest at either end: at the start and at the ego's
stop. Under braking at ``beta``, ``d/dt (r_long + v^2 / (2 beta)) = 0``, so ``h`` rises by
``tau beta`` per second; the same holds exactly per stage of the discretised model. ``h >= 0``
is therefore controlled-invariant, and the DT-CBF rows keep it.

What is kept, exactly (one step). Fix a CAV, a control tick ``k`` and a vehicle ``j`` that
its selection at ``k`` constrains with case ``c``: the case, the frame ``theta_k``, the scale
and (case i) the in-path hypothesis are all chosen from the *perception*. Suppose (a) ``j``'s
true (x, y, vx, vy) lies in the box ``z_hat +- eps``; (b) over the stage ``j``'s true position
stays in that box's constant-velocity tube, whose along-lane velocity is clipped at 0 for the
cases other than (iii) unless ``j``'s lane report names a lane against the ego's way
(``no_reverse``, :attr:`~safe_rmm.control.neighbours.Neighbour.forward`); (c) the QP is
solved, the plan's first stage passes the nonlinear DT-CBF check (``MpcConfig.cbf_tol``)
and is applied, not the fallback; (d) the worst case ``b_k`` over the box is ``>= 0``. Then
the case-``c`` barrier at ``j``'s true position one stage later is
``>= (1 - gamma) b_k - cbf_tol >= -cbf_tol``: the vertex value is
the exact minimum over the tube's box, which contains the truth by (a) and (b). By induction
the barrier stays ``>= -cbf_tol`` while the pair stays selected with the same case, frame and
scale, with no fallback, and (a) and (b) hold. Nothing is claimed across: a pair newly selected
or whose case changed; a fallback; a worst case already negative (recovery asks only
``b_{k+1} >= b_k``); a vehicle that moves backward along the ego lane while (b) assumes it
does not (an unreported oncoming vehicle whose velocity error makes it look possibly along: it
is then a case-i vehicle, not a crossing one); the frame turning between ticks; the scale of a
lane-change rear vehicle growing between ticks (it is that vehicle's worst-case speed over its
box, ``|v_hat| + eps`` (:attr:`~safe_rmm.control.neighbours.Neighbour.fixed_speed`): a
perception that moves inside the box from one tick to the next can raise it, which widens the
ellipse, a larger margin than the one kept, with nothing moving closer). Contact needs
more than a negative barrier: ``b >= 0`` of *any* case excludes overlap (coverage,
:mod:`~safe_rmm.control.barrier_config`), and the crossing ellipse (``a v0`` = 7 m) reaches
beyond the conflict zone a yielder stops at.

This is the controller's own barrier. The evaluation metric
(:func:`safe_rmm.eval.metrics.true_min_barrier`) re-selects pairs and cases from the truth,
so it goes negative where the kept barrier does not (a vehicle whose box reaches both the ego's
corridor and a crossing lane: case i for the controller, case iii for the metric, two
ellipses). :mod:`safe_rmm.eval.barrier_audit` evaluates the kept barrier at the truth every
tick and files each negative under the premise that failed; ``tests/eval/
test_barrier_audit.py`` checks that none is left unexplained on episodes where they occur.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from safe_rmm.control.barrier_config import VERTEX, CaseParams


def to_frame(dx: np.ndarray, dy: np.ndarray, theta: float) -> tuple[np.ndarray, np.ndarray]:
    """World offsets -> (long, lat) in the frame of heading ``theta``."""
    c, s = np.cos(theta), np.sin(theta)
    return c * dx + s * dy, -s * dx + c * dy


def ellipse(
    x_i: np.ndarray,
    p_j: np.ndarray,
    theta: float,
    case: CaseParams,
    v_scale: np.ndarray | None = None,
) -> np.ndarray:
    """Barrier value; ``x_i`` (..., 4), ``p_j`` (..., 2) -> (...). ``v_scale`` default ``v_i``."""
    rl, rt = to_frame(x_i[..., 0] - p_j[..., 0], x_i[..., 1] - p_j[..., 1], theta)
    s = (x_i[..., 3] if v_scale is None else v_scale) + case.v0
    return rl**2 / (case.a * s) ** 2 + rt**2 / (case.b * s) ** 2 - 1.0


def ellipse_grad(
    x_i: np.ndarray, p_j: np.ndarray, theta: float, case: CaseParams
) -> tuple[np.ndarray, np.ndarray]:
    """(db/dx_i (..., 4), db/dp_j (..., 2)) of the ego-scaled ellipse."""
    c, s_ = np.cos(theta), np.sin(theta)
    rl, rt = to_frame(x_i[..., 0] - p_j[..., 0], x_i[..., 1] - p_j[..., 1], theta)
    s = x_i[..., 3] + case.v0
    gl, gt = 2 * rl / (case.a * s) ** 2, 2 * rt / (case.b * s) ** 2
    gx, gy = c * gl - s_ * gt, s_ * gl + c * gt
    bval = rl**2 / (case.a * s) ** 2 + rt**2 / (case.b * s) ** 2 - 1.0
    dxi = np.stack([gx, gy, np.zeros_like(gx), -2.0 * (bval + 1.0) / s], axis=-1)
    return dxi, -dxi[..., :2]


def lie_derivatives(
    x_i: np.ndarray,
    p_j: np.ndarray,
    v_j: np.ndarray,
    theta: float,
    case: CaseParams,
    wheelbase: float,
) -> tuple[np.ndarray, np.ndarray]:
    """``L_f b`` (...) with the other's drift ``v_j`` (..., 2), and ``L_g b`` (..., 2).

    ``L_f b = db/dx_i . f(x_i) + db/dp_j . v_j``; ``L_g b = db/dx_i . g(x_i)`` = (-2(b+1)/s, 0):
    steering has relative degree 2, braking always increases b-dot.
    """
    dxi, dpj = ellipse_grad(x_i, p_j, theta, case)
    v, psi = x_i[..., 3], x_i[..., 2]
    lf = dxi[..., 0] * v * np.cos(psi) + dxi[..., 1] * v * np.sin(psi)
    lf = lf + (dpj * v_j).sum(-1)
    lg = np.stack([dxi[..., 3], dxi[..., 2] * v / wheelbase], axis=-1)
    return lf, lg


@njit(cache=True)
def worst_barrier(rl, rt, v, lo_l, hi_l, lo_t, hi_t, a, b, v0, fixed_scale, mode):
    """Worst-case barrier over frame intervals and its gradient in (r_long, r_lat, v).

    Args:
        rl, rt: ego position in the frame [m]; v: ego speed [m/s].
        lo_*, hi_*: interval of the other's frame position per axis [m].
        fixed_scale: the speed used in the scale if >= 0 (rear case), else the ego speed.
        mode: VERTEX (exact nearest point) or LIPSCHITZ (centre value minus gradient bound).

    Returns:
        (b_min, d/d rl, d/d rt, d/d v).
    """
    s = (fixed_scale if fixed_scale >= 0.0 else max(v, 0.0)) + v0
    ia, ib = 1.0 / (a * s) ** 2, 1.0 / (b * s) ** 2
    if mode == VERTEX:
        dl = max(lo_l - rl, rl - hi_l, 0.0)  # distance from the interval
        dt = max(lo_t - rt, rt - hi_t, 0.0)
        sl = -1.0 if lo_l - rl >= rl - hi_l else 1.0  # d dl / d rl when dl > 0
        st = -1.0 if lo_t - rt >= rt - hi_t else 1.0
        q = dl * dl * ia + dt * dt * ib
        gl, gt = 2.0 * dl * sl * ia, 2.0 * dt * st * ib
    else:
        cl, ct = rl - 0.5 * (lo_l + hi_l), rt - 0.5 * (lo_t + hi_t)
        hl, ht = 0.5 * (hi_l - lo_l), 0.5 * (hi_t - lo_t)
        q = (cl * cl - 2.0 * (abs(cl) + hl) * hl) * ia + (ct * ct - 2.0 * (abs(ct) + ht) * ht) * ib
        gl = (2.0 * cl - 2.0 * np.sign(cl) * hl) * ia
        gt = (2.0 * ct - 2.0 * np.sign(ct) * ht) * ib
    gv = -2.0 * q / s if (fixed_scale < 0.0 and v > 0.0) else 0.0
    return q - 1.0, gl, gt, gv


@njit(cache=True)
def stop_barrier(rl, v, wall, lag, decel, scale):
    """Stopping-distance barrier ``h`` (module doc) and its gradient in (r_long, v).

    Args:
        rl: ego frame position [m]; v: ego speed [m/s]; wall: ``W`` [m];
        lag: ``tau`` [s]; decel: ``beta`` [m/s^2]; scale: divides ``h`` [m].
    """
    vp = max(v, 0.0)
    h = (wall - rl - lag * vp - vp * vp / (2.0 * decel)) / scale
    return h, -1.0 / scale, -(lag + vp / decel) / scale


def _min_bilinear(d_hat, e_p, vr_hat, e_v, kappa):
    """Exact min of ``2 d vr + kappa d^2`` over ``|d - d_hat| <= e_p``, ``|vr - vr_hat| <= e_v``.

    For fixed d the term is linear in vr (worst ``vr_hat - sign(d) e_v``); what remains is
    piecewise quadratic in d with a kink at 0: compare the ends, 0 and the stationary points.
    """
    lo, hi = d_hat - e_p, d_hat + e_p
    cands = [lo, hi]
    if lo < 0.0 < hi:
        cands.append(0.0)
    if kappa > 0:
        for root in ((e_v - vr_hat) / kappa, -(vr_hat + e_v) / kappa):
            if lo < root < hi:
                cands.append(root)
    d = np.array(cands)
    return float(np.min(2 * d * vr_hat - 2 * np.abs(d) * e_v + kappa * d * d))


def robust_cbf_condition(
    x_i: np.ndarray,
    u: np.ndarray,
    z_hat: np.ndarray,
    eps,
    theta: float,
    case: CaseParams,
    k: float,
    mode: str = "vertex",
) -> float:
    """``min over |w|_inf <= eps`` of ``L_f b + L_g b u + k b`` at the true state ``z_hat - w``.

    The continuous-time robust CBF condition (paper Eq. robust_trust_cbf_condition) for one ego
    state ``x_i`` (4,), input ``u`` (2,), measurement ``z_hat`` = (x, y, vx, vy) and class-K
    gain ``k`` [1/s]. Separable per frame axis; exact (vertex and stationary points) for a box
    aligned with the frame, conservative (enclosing box) otherwise; ``lipschitz`` subtracts the
    gradient bound instead.
    """
    c, s_ = abs(np.cos(theta)), abs(np.sin(theta))
    ep = (c * eps[0] + s_ * eps[1], s_ * eps[0] + c * eps[1])
    ev = (c * eps[2] + s_ * eps[3], s_ * eps[2] + c * eps[3])
    rl, rt = to_frame(x_i[0] - z_hat[0], x_i[1] - z_hat[1], theta)
    vi = (x_i[3] * np.cos(x_i[2]), x_i[3] * np.sin(x_i[2]))
    vil, vit = to_frame(vi[0], vi[1], theta)
    vjl, vjt = to_frame(z_hat[2], z_hat[3], theta)
    s = x_i[3] + case.v0
    kappa = k - 2.0 * u[0] / s
    total = -k
    for d_hat, vr_hat, e_p, e_v, w in (
        (rl, vil - vjl, ep[0], ev[0], case.a),
        (rt, vit - vjt, ep[1], ev[1], case.b),
    ):
        scale = 1.0 / (w * s) ** 2
        if mode == "vertex":
            total += scale * _min_bilinear(d_hat, e_p, vr_hat, e_v, kappa)
        else:
            grad_d = 2 * (abs(vr_hat) + e_v) + 2 * abs(kappa) * (abs(d_hat) + e_p)
            grad_v = 2 * (abs(d_hat) + e_p)
            centre = 2 * d_hat * vr_hat + kappa * d_hat**2
            total += scale * (centre - grad_d * e_p - grad_v * e_v)
    return float(total)
