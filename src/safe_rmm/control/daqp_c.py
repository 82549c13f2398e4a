"""DAQP's C entry points called from compiled code, without its Python wrapper.

``daqp.solve`` costs about 40-50 us per call on the MPC's least-distance problems, of which
the solve itself (one or two active-set iterations when warm-started) is the smaller part: the
rest is the wrapper's argument conversion, its copies of the sense array and the returned
dual, and the dictionary it builds. The wrapper is a thin layer over
``daqp_quadprog(DAQPResult*, DAQPProblem*, DAQPSettings*)``, whose symbols the installed
extension module exports; this module makes that function (and ``daqp_default_settings``,
``daqp_dual_init_active``) callable from numba (:func:`quadprog`), so that the LDP, the solve
and the expansion of its solution run in one compiled call (:mod:`~safe_rmm.control.
mpc_dense`). It performs the very same calls as ``daqp.solve(None, None, A, bupper, blower,
sense, eps_prox=0, iter_limit=..., dual_start=lam)``, so the results are the same bits (a test
compares both on recorded problems).

The three records below are the C structs of DAQP's ``types.h`` and ``api.h`` for the version
in :data:`LAYOUT_VERSION` (double precision, x86-64 alignment, as numpy's ``align=True`` lays
them out); :data:`DIRECT` is False for any other installed version, and the callers then use
``daqp.solve``. Pointers are stored as integers (``intp``).
"""

from __future__ import annotations

from importlib.metadata import version

import daqp
import llvmlite.binding as llvm
import numpy as np
from numba import njit, types

LAYOUT_VERSION = "0.11.0"
DIRECT = version("daqp") == LAYOUT_VERSION

PROBLEM = np.dtype(
    [
        ("n", np.int32),
        ("m", np.int32),
        ("ms", np.int32),
        ("H", np.intp),
        ("f", np.intp),
        ("A", np.intp),
        ("bupper", np.intp),
        ("blower", np.intp),
        ("sense", np.intp),
        ("break_points", np.intp),
        ("nh", np.int32),
        ("problem_type", np.int32),
    ],
    align=True,
)
_TOLERANCES = ("primal_tol", "dual_tol", "zero_tol", "pivot_tol", "progress_tol")
_REALS = ("fval_bound", "eps_prox", "eta_prox", "rho_soft", "rel_subopt", "abs_subopt")
_REALS2 = ("sing_tol", "refactor_tol", "time_limit", "w_soft")
SETTINGS = np.dtype(
    [(name, np.float64) for name in _TOLERANCES]
    + [("cycle_tol", np.int32), ("iter_limit", np.int32)]
    + [(name, np.float64) for name in _REALS + _REALS2]
    + [("eq_reduction", np.int32), ("presolve", np.int32)],
    align=True,
)
RESULT = np.dtype(
    [
        ("x", np.intp),
        ("lam", np.intp),
        ("fval", np.float64),
        ("soft_slack", np.float64),
        ("exitflag", np.int32),
        ("iter", np.int32),
        ("nodes", np.int32),
        ("solve_time", np.float64),
        ("setup_time", np.float64),
    ],
    align=True,
)
# sizeof() of the C structs (types.h, api.h of LAYOUT_VERSION)
assert (PROBLEM.itemsize, SETTINGS.itemsize, RESULT.itemsize) == (80, 136, 64)

if DIRECT:  # the extension's exported symbols become visible to compiled code
    llvm.load_library_permanently(daqp.__file__)
_void3 = types.void(types.voidptr, types.voidptr, types.voidptr)
_quadprog = types.ExternalFunction("daqp_quadprog", _void3)
_default_settings = types.ExternalFunction("daqp_default_settings", types.void(types.voidptr))
_dual_init = types.ExternalFunction(
    "daqp_dual_init_active", types.void(types.voidptr, types.voidptr)
)


class Workspace:
    """The three C records of one solver (allocated once, rewritten per call)."""

    def __init__(self, iter_limit: int) -> None:
        if not DIRECT:
            raise RuntimeError(
                f"safe_rmm.control.daqp_c: struct layouts are for daqp {LAYOUT_VERSION}, "
                f"installed is {version('daqp')}"
            )
        self.problem = np.zeros(1, PROBLEM)
        self.settings = np.zeros(1, SETTINGS)
        self.result = np.zeros(1, RESULT)
        _settings(self.settings, iter_limit)

    def records(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(problem, settings, result): the ``ws`` argument of :func:`quadprog`."""
        return self.problem, self.settings, self.result


@njit(cache=True)
def _settings(settings, iter_limit):
    """DAQP's default settings, then ``eps_prox = 0`` (no proximal term: H is the identity)
    and ``iter_limit``."""
    _default_settings(settings.ctypes.data)
    settings[0].eps_prox = 0.0
    settings[0].iter_limit = iter_limit


@njit(cache=True)
def quadprog(ws, rows, upper, lower, sense, x, lam, warm):
    """Solve the LDP ``min 0.5 |x|^2`` s.t. ``lower <= (x, rows x) <= upper`` with DAQP.

    ``ws``: (problem, settings, result) records of a :class:`Workspace`; ``rows`` (g, n)
    C-contiguous; ``upper``/``lower`` (n + g,) the simple bounds of ``x`` first; ``sense``
    (n + g,) int32, overwritten; ``x`` (n,) and ``lam`` (n + g,) receive the primal and dual
    solution. With ``warm``, ``lam`` holds the duals of an earlier solve with the same rows on
    entry, and the working set starts from their signs (``dual_start`` of ``daqp.solve``).
    Returns (exitflag, iterations).
    """
    problem, settings, result = ws
    n, m = rows.shape[1], upper.shape[0]
    sense[:] = 0
    p = problem[0]
    p.n, p.m, p.ms = n, m, m - rows.shape[0]
    p.H, p.f, p.break_points, p.nh, p.problem_type = 0, 0, 0, 0, 0
    p.A, p.bupper, p.blower = rows.ctypes.data, upper.ctypes.data, lower.ctypes.data
    p.sense = sense.ctypes.data
    if warm:
        _dual_init(problem.ctypes.data, lam.ctypes.data)
    r = result[0]
    r.x, r.lam = x.ctypes.data, lam.ctypes.data
    _quadprog(result.ctypes.data, problem.ctypes.data, settings.ctypes.data)
    return result[0].exitflag, result[0].iter
