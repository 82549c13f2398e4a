"""The top-level run configuration: one validated record per component, and its loaders.

``load_config("highway", config_file="my.toml", sets=["scenario.n_lanes=4"])`` starts from the
defaults of every component, merges the TOML file, then the ``--set`` overrides, and validates
the result once; any unknown key or bad value raises :class:`~safe_rmm.config.ConfigError`
naming the field.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from typing import Annotated, Any

from pydantic import BaseModel, Field, ValidationError, model_validator

from safe_rmm.baselines.rule_config import RuleConfig
from safe_rmm.config import ConfigError, Frozen, deep_merge, parse_sets, read_toml, validate
from safe_rmm.control.barrier_config import BarrierConfig
from safe_rmm.control.mpc_model import MpcConfig
from safe_rmm.control.pid import PidConfig
from safe_rmm.control.planner import PlannerConfig
from safe_rmm.control.shield_config import ShieldConfig
from safe_rmm.control.simple import SimpleConfig
from safe_rmm.env.noise import NOISES, NoiseConfig
from safe_rmm.env.observation import ObservationConfig
from safe_rmm.env.reward import RewardConfig
from safe_rmm.env.sections import EnvConfig
from safe_rmm.marl.config import TrainConfig
from safe_rmm.robustness import PERCEPTION_BOUND, RobustnessConfig
from safe_rmm.scenarios.highway import HighwayConfig
from safe_rmm.scenarios.intersection import IntersectionConfig
from safe_rmm.scenarios.intersection_dense import IntersectionDenseConfig
from safe_rmm.scenarios.limits import clipped_fields
from safe_rmm.sim.drivers import DriverConfig
from safe_rmm.sim.dynamics import VehicleConfig

BOUND_FIELDS: dict[tuple[str, str], Callable[[RobustnessConfig], Any]] = {
    ("barrier", "epsilon"): lambda r: r.epsilon,
    # None is the shield's own default, PERCEPTION_BOUND: kept at that value so that the
    # configs saved before the robustness section dump (and fingerprint) as they did
    ("shield", "error_bound"): lambda r: None if r.uniform == PERCEPTION_BOUND else r.uniform,
    ("rule", "epsilon"): lambda r: r.position,
    ("rule", "epsilon_speed"): lambda r: r.speed,
    ("train", "eps_max"): lambda r: r.uniform,
}
"""(section, field) of every consumer of the perception bound, and its value from the
``robustness`` section (:mod:`safe_rmm.robustness`)."""


def _as_bound(value: Any, width: int = 1) -> tuple[float, ...] | None:
    """A consumer's bound as given, normalised for comparison to ``width`` components (a number
    stands for all, None for the shield's default); None when it is no valid bound
    (non-finite, negative, not a number), which that field's own validation then refuses."""
    if value is None:
        value = PERCEPTION_BOUND
    items = value if isinstance(value, list | tuple) else [value] * width
    if not all(isinstance(v, int | float) and not isinstance(v, bool) for v in items):
        return None
    if not all(math.isfinite(v) and v >= 0 for v in items):
        return None
    return tuple(float(v) for v in items)


class Config(Frozen):
    """Everything that defines an environment run."""

    scenario: Annotated[
        IntersectionConfig | HighwayConfig | IntersectionDenseConfig, Field(discriminator="name")
    ]
    env: EnvConfig = EnvConfig()
    robustness: RobustnessConfig = RobustnessConfig()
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

    @model_validator(mode="before")
    @classmethod
    def _perception_bound(cls, data: Any) -> Any:
        """Give every consumer of the perception bound (:data:`BOUND_FIELDS`) its value from the
        ``robustness`` section; one that the configuration sets itself must agree with it (a
        saved run's config holds them all), else it is refused naming both fields."""
        if not isinstance(data, dict):
            return data
        try:
            rob = RobustnessConfig.model_validate(data.get("robustness", {}))
        except ValidationError:
            return data  # the field's validation refuses it, naming it
        data, conflicts = dict(data), []
        for (name, field), of in BOUND_FIELDS.items():
            want, section = of(rob), data.get(name, {})
            if isinstance(section, BaseModel):
                given, value = field in section.model_fields_set, getattr(section, field)
            elif isinstance(section, dict):
                given, value = field in section, section.get(field)
            else:
                continue  # not a section: its validation refuses it
            if not given:
                update = {field: want}
                data[name] = (
                    section.model_copy(update=update)
                    if isinstance(section, BaseModel)
                    else {**section, **update}
                )
                continue
            width = len(want) if isinstance(want, tuple) else 1
            got = _as_bound(value, width)
            if got is not None and got != _as_bound(want, width):
                conflicts.append(
                    f"{name}.{field} = {value!r} contradicts robustness.epsilon = "
                    f"{list(rob.epsilon)} (which gives {name}.{field} = {want!r})"
                )
        if conflicts:
            raise ValueError(
                "; ".join(conflicts) + ": every consumer takes its perception bound from "
                "robustness.epsilon; set that alone (--set robustness.epsilon=...)"
            )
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

    def noise_beyond_bound(self) -> list[str]:
        """The noise models (:data:`~safe_rmm.env.noise.NOISES`) whose error can exceed
        ``robustness.epsilon`` on some component: where the robust guarantee does not hold."""
        eps = self.robustness.epsilon
        return [
            name
            for name in NOISES
            if any(b > e for b, e in zip(self.noise.bounds(name), eps, strict=True))
        ]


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
    data: dict[str, Any] = deep_merge({}, _bounds_dropped(base or {}))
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


def _bounds_dropped(base: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` (e.g. a saved run's dumped config) less the consumers' bounds that its own
    ``robustness`` section gives them: they follow the section, so that a
    ``--set robustness.epsilon=...`` on top reaches them; a bound that disagrees is kept
    (and refused by :class:`Config`)."""
    data = dict(base)
    try:
        rob = RobustnessConfig.model_validate(data["robustness"])
    except (KeyError, ValidationError):
        return data
    for (name, field), of in BOUND_FIELDS.items():
        section, want = data.get(name), of(rob)
        if isinstance(section, Mapping) and field in section:
            width = len(want) if isinstance(want, tuple) else 1
            if _as_bound(section[field], width) == _as_bound(want, width):
                data[name] = {k: v for k, v in section.items() if k != field}
    return data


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
