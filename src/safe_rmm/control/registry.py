"""The ``CONTROLLERS`` registry: name -> factory taking the run config."""

from __future__ import annotations

from collections.abc import Callable

from safe_rmm.control.base import Controller
from safe_rmm.control.simple import LaneKeepingController


def _robust_mpc(cfg) -> Controller:
    from safe_rmm.control.mpc import RobustMpcCbf

    return RobustMpcCbf(cfg.vehicle, cfg.mpc, cfg.barrier)


def _mpc(cfg) -> Controller:
    """The same MPC without robustness (epsilon = 0): the negative control."""
    from safe_rmm.control.mpc import RobustMpcCbf

    return RobustMpcCbf(cfg.vehicle, cfg.mpc.model_copy(update={"robust": False}), cfg.barrier)


def _nonlinear_mpc(cfg) -> Controller:
    from safe_rmm.control.nmpc import NonlinearMpcCbf

    return NonlinearMpcCbf(cfg.vehicle, cfg.mpc, cfg.barrier)


def _pid(cfg) -> Controller:
    from safe_rmm.control.pid import PidController

    return PidController(cfg.pid)


def _pid_shield(cfg) -> Controller:
    from safe_rmm.control.shielded_pid import ShieldedPid

    return ShieldedPid(cfg.shield, cfg.pid)


CONTROLLERS: dict[str, Callable[..., Controller]] = {
    "simple": lambda cfg: LaneKeepingController(cfg.simple),
    "robust_mpc": _robust_mpc,
    "mpc": _mpc,
    "nonlinear_mpc": _nonlinear_mpc,
    "pid": _pid,
    "pid_shield": _pid_shield,
}


def make_controller(name: str, cfg) -> Controller:
    """Build controller ``name`` for run config ``cfg``."""
    if name not in CONTROLLERS:
        raise ValueError(f"controller: unknown {name!r}; choose from {sorted(CONTROLLERS)}")
    return CONTROLLERS[name](cfg)


def fresh_controller(ctrl: Controller) -> Controller:
    """A new controller of the same kind and settings as ``ctrl`` (for a twin environment)."""
    from safe_rmm.control.mpc_base import MpcCbfBase

    if isinstance(ctrl, MpcCbfBase):
        return type(ctrl)(ctrl.vehicle, ctrl.cfg, ctrl.barrier)
    import copy

    return copy.deepcopy(ctrl)
