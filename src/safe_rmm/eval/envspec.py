"""A picklable environment factory (for worker processes and Ray workers)."""

from __future__ import annotations

from dataclasses import dataclass

from safe_rmm.control.registry import make_controller
from safe_rmm.env.cav_env import CavEnv
from safe_rmm.settings import Config


@dataclass(frozen=True)
class EnvSpec:
    """Everything needed to rebuild an environment in another process."""

    cfg: Config
    noise: str = "none"
    controller: str = "simple"

    def __call__(self) -> CavEnv:
        return CavEnv(
            self.cfg, noise=self.noise, controller=make_controller(self.controller, self.cfg)
        )
