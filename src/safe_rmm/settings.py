"""The top-level run configuration: one validated record per component, and its loaders.

``load_config("highway", config_file="my.toml", sets=["scenario.n_lanes=4"])`` starts from the
defaults of every component, merges the TOML file, then the ``--set`` overrides, and validates
the result once; any unknown key or bad value raises :class:`~safe_rmm.config.ConfigError`
naming the field.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Annotated, Any

from pydantic import Field, model_validator

from safe_rmm.baselines.rule import RuleConfig
from safe_rmm.config import ConfigError, Frozen, deep_merge, parse_sets, read_toml, validate
from safe_rmm.control.barrier import BarrierConfig
from safe_rmm.control.mpc_model import MpcConfig
from safe_rmm.control.pid import PidConfig
from safe_rmm.control.planner import PlannerConfig
from safe_rmm.control.shield import ShieldConfig
from safe_rmm.control.simple import SimpleConfig
from safe_rmm.env.noise import NoiseConfig
from safe_rmm.env.observation import ObservationConfig
from safe_rmm.env.reward import RewardConfig
from safe_rmm.env.sections import EnvConfig
from safe_rmm.marl.config import TrainConfig
from safe_rmm.scenarios.highway import HighwayConfig
from safe_rmm.scenarios.intersection import IntersectionConfig
from safe_rmm.scenarios.intersection_dense import IntersectionDenseConfig
from safe_rmm.scenarios.limits import clipped_fields
from safe_rmm.sim.drivers import DriverConfig
from safe_rmm.sim.dynamics import VehicleConfig


class Config(Frozen):
    """Everything that defines an environment run."""

    scenario: Annotated[
        IntersectionConfig | HighwayConfig | IntersectionDenseConfig, Field(discriminator="name")
    ]
    env: EnvConfig = EnvConfig()
    noise: NoiseConfig = NoiseConfig()
    vehicle: VehicleConfig = VehicleConfig()
    drivers: DriverConfig = DriverConfig()
    planner: PlannerConfig = PlannerConfig()
    mpc: MpcConfig = MpcConfig()
    barrier: BarrierConfig = BarrierConfig()
    pid: PidConfig = PidConfig()
    shield: ShieldConfig = ShieldConfig()
    simple: SimpleConfig = SimpleConfig()
    rule: RuleConfig = RuleConfig()
    observation: ObservationConfig = ObservationConfig()
    reward: RewardConfig = RewardConfig()
    train: TrainConfig = TrainConfig()

    @model_validator(mode="before")
    @classmethod
    def _coordinated_observes_conflicts(cls, data: Any) -> Any:
        """The coordinated action set turns the observation's conflict block on unless the
        configuration sets ``observation.conflict_features`` itself."""
        if isinstance(data, dict):
            planner = data.get("planner") or {}
            coordinated = (
                planner.get("action_set")
                if isinstance(planner, dict)
                else getattr(planner, "action_set", None)
            ) == "coordinated"
            obs = data.get("observation")
            if coordinated and (
                obs is None or (isinstance(obs, dict) and "conflict_features" not in obs)
            ):
                data = {**data, "observation": {**(obs or {}), "conflict_features": True}}
        return data

    @model_validator(mode="after")
    def _check(self) -> Config:
        if self.mpc.heading_bound and self.mpc.heading_margin >= self.barrier.ego_heading_max:
            raise ValueError(
                f"mpc.heading_margin ({self.mpc.heading_margin}) must be below the "
                f"barrier's ego_heading_max ({self.barrier.ego_heading_max})"
            )
        clipped = clipped_fields(self.scenario, self.vehicle, self.drivers)
        if clipped:
            raise ValueError("; ".join(clipped))
        return self


PAPER_SCENARIOS = ("intersection", "highway")  # Table I; what ``reproduce`` runs by default
SCENARIO_NAMES = (*PAPER_SCENARIOS, "intersection_dense")


def load_config(
    scenario: str | None = None,
    config_file: str | None = None,
    sets: Iterable[str] = (),
    overrides: Mapping[str, Any] | None = None,
    base: Mapping[str, Any] | None = None,
) -> Config:
    """Defaults < ``base`` (e.g. a method's) < TOML file < ``overrides`` < ``--set`` items,
    validated once."""
    data: dict[str, Any] = deep_merge({}, base or {})
    if config_file:
        data = deep_merge(data, read_toml(config_file))
    if overrides:
        data = deep_merge(data, overrides)
    data = deep_merge(data, parse_sets(sets))
    scen = data.setdefault("scenario", {})
    if not isinstance(scen, dict):
        raise ConfigError("scenario: expected a table of scenario fields")
    if scenario is not None:
        _check_scenario_name(scenario, config_file, overrides, sets)
        scen["name"] = scenario
    name = scen.setdefault("name", "intersection")
    if name not in SCENARIO_NAMES:
        raise ConfigError(f"scenario.name: unknown scenario {name!r}; choose from {SCENARIO_NAMES}")
    return validate(Config, data)


def _check_scenario_name(
    scenario: str, config_file: str | None, overrides: Mapping[str, Any] | None, sets: Iterable[str]
) -> None:
    """Refuse a ``scenario.name`` from the file, ``overrides`` or ``--set`` that differs from
    the scenario asked for explicitly (``--scenario``), instead of silently ignoring it."""
    layers = [("--set", parse_sets(sets)), ("overrides", overrides or {})]
    if config_file:
        layers.append((f"config file {config_file}", read_toml(config_file)))
    for where, layer in layers:
        scen = layer.get("scenario")
        name = scen.get("name") if isinstance(scen, Mapping) else None
        if name is not None and name != scenario:
            raise ConfigError(
                f"scenario.name: {where} asks for {name!r} but the scenario is "
                f"{scenario!r} (--scenario); give only one of them"
            )


def flat_overrides(cfg_fields: Mapping[str, Any]) -> dict[str, Any]:
    """Map ``make_env(**kw)`` keywords to sections: a section name takes a dict, and a bare
    field name goes to the one section that has it (``n_lanes=4`` -> ``scenario.n_lanes``).
    The rule policy's section (not the environment's) takes only a dict (``rule={...}``)."""
    sections = {name: f.annotation for name, f in Config.model_fields.items()}
    out: dict[str, Any] = {}
    for key, value in cfg_fields.items():
        if key in sections:
            out = deep_merge(out, {key: value})
            continue
        owners = [
            s for s in sections if s not in ("scenario", "rule") and key in _fields_of(sections[s])
        ]
        if key in IntersectionConfig.model_fields or key in HighwayConfig.model_fields:
            owners.append("scenario")
        if len(owners) != 1:
            raise ConfigError(f"{key}: unknown or ambiguous setting (found in {owners or 'none'})")
        out = deep_merge(out, {owners[0]: {key: value}})
    return out


def _fields_of(model: Any) -> set[str]:
    return set(getattr(model, "model_fields", {}))
