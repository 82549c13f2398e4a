"""The configuration sections the environment reads, and its own section (``env``).

:class:`CavEnv <safe_rmm.env.cav_env.CavEnv>` takes any record with these sections
(:class:`EnvSections`), not the whole run configuration: the run config
(:class:`safe_rmm.settings.Config`, a layer above) is one such record, and the learner's,
the controllers' and the rule policy's sections stay out of the environment's reach.
"""

from __future__ import annotations

from typing import Literal, Protocol

from pydantic import Field, model_validator

from safe_rmm.config import Frozen
from safe_rmm.control.barrier_config import BarrierConfig
from safe_rmm.control.base import CONTROL_TICK
from safe_rmm.control.planner import PlannerConfig
from safe_rmm.control.simple import SimpleConfig
from safe_rmm.env.noise import NoiseConfig
from safe_rmm.env.observation import ObservationConfig
from safe_rmm.env.reward import RewardConfig
from safe_rmm.scenarios.highway import HighwayConfig
from safe_rmm.scenarios.intersection import IntersectionConfig
from safe_rmm.scenarios.intersection_dense import IntersectionDenseConfig
from safe_rmm.sim.drivers import DriverConfig
from safe_rmm.sim.dynamics import VehicleConfig
from safe_rmm.sumo.config import SumoConfig


class EnvConfig(Frozen):
    """Time scales of the hierarchy (SPEC 1), the efficiency discount and the simulator."""

    decision_period: float = Field(0.2, gt=0, description="policy decision period [s]")
    control_period: float = Field(CONTROL_TICK, gt=0, description="controller tick [s]")
    substep: float = Field(0.01, gt=0, le=0.01, description="physics substep [s] (<= 0.01)")
    gamma: float = Field(0.99, gt=0, le=1, description="discount of the efficiency return")
    backend: Literal["builtin", "sumo"] = Field(
        "builtin",
        description="simulator of the HDVs: builtin, or sumo (co-simulation with "
        "Eclipse SUMO, safe_rmm.sumo); CAVs always follow our truth model",
    )
    sumo: SumoConfig = Field(SumoConfig(), description="options of the sumo backend")

    @model_validator(mode="after")
    def _check(self) -> EnvConfig:
        ratio = self.decision_period / self.control_period
        if abs(ratio - round(ratio)) > 1e-9 or ratio < 1:
            raise ValueError("decision_period must be a whole multiple of control_period")
        if self.substep > self.control_period:
            raise ValueError("substep must not exceed control_period")
        return self

    @property
    def ticks_per_decision(self) -> int:
        return int(round(self.decision_period / self.control_period))


class EnvSections(Protocol):
    """The sections of a run configuration that the environment reads (read-only).

    ``barrier`` is the perception bound and ellipse geometry that rendering draws; the
    lane-keeping controller's ``simple`` section is the default controller's.
    """

    @property
    def scenario(self) -> IntersectionConfig | HighwayConfig | IntersectionDenseConfig: ...
    @property
    def env(self) -> EnvConfig: ...
    @property
    def noise(self) -> NoiseConfig: ...
    @property
    def vehicle(self) -> VehicleConfig: ...
    @property
    def drivers(self) -> DriverConfig: ...
    @property
    def planner(self) -> PlannerConfig: ...
    @property
    def observation(self) -> ObservationConfig: ...
    @property
    def reward(self) -> RewardConfig: ...
    @property
    def simple(self) -> SimpleConfig: ...
    @property
    def barrier(self) -> BarrierConfig: ...
