"""The ``CONTROLLERS`` registry: name -> factory taking the run config."""

from __future__ import annotations

from collections.abc import Callable

from safe_rmm.control.base import Controller
from safe_rmm.control.simple import LaneKeepingController

CONTROLLERS: dict[str, Callable[..., Controller]] = {
    "simple": lambda cfg: LaneKeepingController(),
}


def make_controller(name: str, cfg) -> Controller:
    """Build controller ``name`` for run config ``cfg``."""
    if name not in CONTROLLERS:
        raise ValueError(f"controller: unknown {name!r}; choose from {sorted(CONTROLLERS)}")
    return CONTROLLERS[name](cfg)
