"""The values of the MPC-CBF's QP for one SQP linearisation, written by numba into dense buffers.

The variables and rows are laid out by :mod:`~safe_rmm.control.mpc_layout`. The rows, all
linearised around the nominal trajectory: initial state; dynamics; input bounds; steering rate;
v_{k+1} >= 0; v_{k+1} - sigma_k <= v_ref; sigma >= 0; speed CLF
``2 (v - v_r)(a - a_r) + eta_v (v - v_r)^2 <= e_v``; heading CLF
``2 (psi - psi_r) v phi / L + eta_psi (psi - psi_r)^2 <= e_psi``; the heading bound
``|psi_{k+1} - h_{k+1}| <= alpha`` (see :func:`heading_bound`); the hard DT-CBF
``b(X_{k+1}) - (1 - gamma) b(X_k) >= gamma shift`` for each neighbour slot. An unused slot
keeps its entries at zero and infinite bounds.

Cost: ``((a - a_r)/a_max)^2``, ``(phi/phi_max)^2``, input increments, the lateral error
``n_k . (p_k - c_k) - d_ref,k`` over the lane's normal, CLF slacks, and the speed-cap slack.
:func:`fill` writes the dense matrices, which :mod:`~safe_rmm.control.mpc_qp` gathers into the
CSC data arrays of :func:`~safe_rmm.control.mpc_layout.pattern` for OSQP and
:mod:`~safe_rmm.control.mpc_condense` condenses for DAQP (``INF`` is OSQP's infinity).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from safe_rmm.control.mpc_bicycle import step, step_jac
from safe_rmm.control.mpc_layout import (
    N_INPUT,
    N_STATE,
    C,
    W,
    cbf_row,
    dyn_row,
    inp_row,
    qp_layout,
    ucol,
    xcol,
)
from safe_rmm.control.mpc_model import ProblemData
from safe_rmm.control.mpc_slots import cbf_values

INF = 1e30  # == OSQP_INFTY
CBF_ROW_NORM = 30.0


@njit(cache=True)
def wrap(a):
    """Angle ``a`` [rad] wrapped to (-pi, pi]."""
    return np.arctan2(np.sin(a), np.cos(a))


@njit(cache=True)
def lane_heading(refs, k):
    """Lane heading [rad] at stage ``k`` from the unit normal (-sin h, cos h) in ``refs``."""
    return np.arctan2(-refs[k, 2], refs[k, 3])


@njit(cache=True)
def heading_bound(refs, psi_bar, k, alpha, e0):
    """(lo, hi) of psi_k: within ``alpha`` [rad] of the lane heading h_k (unwrapped next to the
    nominal ``psi_bar``), the ego heading the ellipses' coverage assumes
    (``BarrierConfig.ego_heading_max``). A vehicle already further off (``e0`` now) may keep
    that error but not exceed it. ``alpha < 0`` disables the bound."""
    if alpha < 0.0:
        return -INF, INF
    h = psi_bar + wrap(lane_heading(refs, k) - psi_bar)
    lim = max(alpha, e0)
    return h - lim, h + lim


@njit(cache=True)
def fill(buf, pd, n, m, cst, w):
    """Write the QP of one linearisation into :class:`QpBuffers` ``buf`` from the tick's
    :class:`QpData` ``pd`` (horizon ``n``, ``m`` slots); ``cst`` and ``w`` are the arrays of a
    :class:`QpConstants` and a :class:`QpWeights`."""
    d_a, d_p, q, lo, hi = buf.d_a, buf.d_p, buf.q, buf.lo, buf.hi
    x0, u_cur, ubar, xbar, refs = pd.x0, pd.u_cur, pd.ubar, pd.xbar, pd.refs
    vref, aref, vcap, phimax = pd.vref, pd.aref, pd.vcap, pd.phimax
    dt, wb, gam, a_min, a_max = (
        cst[C.dt],
        cst[C.wheelbase],
        cst[C.gamma],
        cst[C.a_min],
        cst[C.a_max],
    )
    rate = cst[C.steer_rate]
    lay = qp_layout(n, m)
    d_a[:, :] = 0.0
    d_p[:, :] = 0.0
    q[:] = 0.0
    for i in range(N_STATE):
        d_a[i, xcol(0, i)] = 1.0
        lo[i] = hi[i] = x0[i]
    for k in range(n):
        ak, bk = step_jac(xbar[k], ubar[k], dt, wb)
        c = step(xbar[k], ubar[k], dt, wb) - ak @ xbar[k] - bk @ ubar[k]
        for i in range(N_STATE):
            r = dyn_row(lay, k, i)
            d_a[r, xcol(k + 1, i)] = 1.0
            for jj in range(N_STATE):
                d_a[r, xcol(k, jj)] -= ak[i, jj]
            for jj in range(N_INPUT):
                d_a[r, ucol(lay, k, jj)] = -bk[i, jj]
            lo[r] = hi[r] = c[i]
        ia, ip = ucol(lay, k, 0), ucol(lay, k, 1)
        iev, iep, isg = lay.ev + k, lay.ep + k, lay.sg + k
        r = inp_row(lay, k, 0)
        d_a[r, ia] = 1.0
        lo[r], hi[r] = a_min, a_max
        r = inp_row(lay, k, 1)
        d_a[r, ip] = 1.0
        lo[r], hi[r] = -phimax[k], phimax[k]
        r = lay.rate + k
        d_a[r, ip] = 1.0
        if k == 0:
            lo[r] = min(u_cur[1] - rate * dt, phimax[0])
            hi[r] = max(u_cur[1] + rate * dt, -phimax[0])
        else:
            d_a[r, ucol(lay, k - 1, 1)] = -1.0
            lo[r], hi[r] = -rate * dt, rate * dt
        iv1 = xcol(k + 1, 3)
        r = lay.v_min + k
        d_a[r, iv1] = 1.0
        lo[r], hi[r] = 0.0, INF
        r = lay.v_cap + k
        d_a[r, iv1] = 1.0
        d_a[r, isg] = -1.0
        lo[r], hi[r] = -INF, vcap
        r = lay.sg_min + k
        d_a[r, isg] = 1.0
        lo[r], hi[r] = 0.0, INF
        # speed CLF, linearised in (v_k, a_k)
        ev, ea = xbar[k, 3] - vref[k], ubar[k, 0] - aref[k]
        dv, da = 2.0 * ea + 2.0 * w[W.rate_v] * ev, 2.0 * ev
        r = lay.clf_v + k
        d_a[r, xcol(k, 3)], d_a[r, ia], d_a[r, iev] = dv, da, -1.0
        lo[r] = -INF
        hi[r] = -(2.0 * ev * ea + w[W.rate_v] * ev * ev) + dv * xbar[k, 3] + da * ubar[k, 0]
        # heading CLF, linearised in (psi_k, v_k, phi_k)
        ep, vk, pk = xbar[k, 2] - refs[k, 5], xbar[k, 3], ubar[k, 1]
        dpsi, dvv, dphi = (
            2 * vk * pk / wb + 2 * w[W.rate_psi] * ep,
            2 * ep * pk / wb,
            2 * ep * vk / wb,
        )
        r = lay.clf_psi + k
        d_a[r, xcol(k, 2)], d_a[r, xcol(k, 3)], d_a[r, ip], d_a[r, iep] = dpsi, dvv, dphi, -1.0
        lo[r] = -INF
        hi[r] = (
            -(2 * ep * vk * pk / wb + w[W.rate_psi] * ep * ep)
            + dpsi * xbar[k, 2]
            + dvv * vk
            + dphi * pk
        )
        # cost: inputs, increments, slacks
        d_p[ia, ia] += 2 * w[W.accel]
        q[ia] -= 2 * w[W.accel] * aref[k]
        d_p[ip, ip] += 2 * w[W.steer]
        for idx, wd, prev in ((ia, w[W.daccel], u_cur[0]), (ip, w[W.dsteer], u_cur[1])):
            d_p[idx, idx] += 2 * wd
            if k == 0:
                q[idx] -= 2 * wd * prev
            else:
                d_p[idx - N_INPUT, idx - N_INPUT] += 2 * wd
                d_p[idx - N_INPUT, idx] -= 2 * wd
        d_p[iev, iev] += 2 * w[W.clf_v]
        d_p[iep, iep] += 2 * w[W.clf_psi]
        d_p[isg, isg] += 2 * w[W.vcap]
        q[isg] += w[W.vcap_lin]
    e0 = abs(wrap(x0[2] - lane_heading(refs, 0)))
    for k in range(n):
        r = lay.heading + k
        d_a[r, xcol(k + 1, 2)] = 1.0
        lo[r], hi[r] = heading_bound(refs, xbar[k + 1, 2], k + 1, cst[C.heading_alpha], e0)
    for k in range(1, n + 1):  # lateral error along the lane normal
        wl = w[W.lat] * (w[W.terminal] if k == n else 1.0)
        nxk, nyk = refs[k, 2], refs[k, 3]
        r0 = nxk * refs[k, 0] + nyk * refs[k, 1] + refs[k, 4]
        ix, iy = xcol(k, 0), xcol(k, 1)
        d_p[ix, ix] += 2 * wl * nxk * nxk
        d_p[iy, iy] += 2 * wl * nyk * nyk
        d_p[ix, iy] += 2 * wl * nxk * nyk
        q[ix] -= 2 * wl * r0 * nxk
        q[iy] -= 2 * wl * r0 * nyk
    for i in range(d_p.shape[0]):
        d_p[i, i] += 1e-6
    val, grad = cbf_values(xbar, pd.cth, pd.sth, pd.iv, pd.par)
    for j in range(m):
        for k in range(n):
            r = cbf_row(lay, j, k)
            if not pd.active[j]:
                lo[r], hi[r] = -INF, INF
                continue
            rhs = -val[j, k + 1] + (1 - gam) * val[j, k] + gam * pd.shift[j]
            nrm = 1e-9
            for c in (0, 1, 3):
                nrm = max(nrm, abs(grad[j, k + 1, c]), abs((1 - gam) * grad[j, k, c]))
            scale = CBF_ROW_NORM / nrm  # row equilibration: OSQP converges far faster
            for c in (0, 1, 3):
                d_a[r, xcol(k + 1, c)] = scale * grad[j, k + 1, c]
                d_a[r, xcol(k, c)] = -scale * (1 - gam) * grad[j, k, c]
                rhs += grad[j, k + 1, c] * xbar[k + 1, c] - (1 - gam) * grad[j, k, c] * xbar[k, c]
            lo[r], hi[r] = scale * rhs, INF


def fill_problem(qp, pd: ProblemData, cst: np.ndarray, w: np.ndarray) -> None:
    """:func:`fill` the buffers of ``qp`` (its ``buffers``, sizes ``n``, ``m``) from one tick's
    problem data ``pd``, constants ``cst`` and weights ``w``."""
    fill(qp.buffers, pd.qp_data(), qp.n, qp.m, cst, w)
