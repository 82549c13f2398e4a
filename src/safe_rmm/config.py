"""Typed, validated configuration shared by every component and the CLI.

Each component's config lives beside it (``VehicleConfig`` in ``sim``, scenario configs in
``scenarios``, ...); this module holds the common base class, the top-level :class:`Config`, and the
loaders that fill it from defaults, a TOML file and ``--set key=value`` overrides. Every source goes
through the same pydantic validation, so an unknown key or a bad value fails at once with an error
that names the field (``scenario.hdv_speed_range: ...``). Floats must be finite everywhere
(``barrier.epsilon=nan`` or ``env.decision_period=inf`` fail here, not deep in a controller).
"""

from __future__ import annotations

import re
import tomllib
import typing
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, ValidationError


class ConfigError(ValueError):
    """An invalid configuration; the message names the offending field."""


class Frozen(BaseModel):
    """Base of every config record: immutable, unknown keys rejected, defaults validated, and
    every float finite (NaN and +-inf are refused, naming the field, in every section)."""

    model_config = ConfigDict(
        frozen=True, extra="forbid", validate_default=True, allow_inf_nan=False
    )


def format_validation_error(
    err: ValidationError, prefix: str = "", model: type[BaseModel] | None = None
) -> str:
    """Render a pydantic error as ``field.path: message`` lines (the scenario union's tag dropped).

    A cross-field check of a section (a model validator) is reported by pydantic at the section;
    when its message starts with a field name of that section (``"hdv_speed_range must ..."``)
    and ``model`` is given, that field is appended to the path (``scenario.hdv_speed_range``).
    """
    lines = []
    for e in err.errors():
        loc = [str(p) for i, p in enumerate(e["loc"]) if not _is_union_tag(e["loc"], i)]
        msg = e["msg"]
        if model is not None and e["type"] == "value_error":
            text = str(e.get("ctx", {}).get("error", msg))
            first = re.match(r"[A-Za-z_]\w*", text)
            if first and first.group() in _fields_at(model, e["loc"]):
                loc.append(first.group())
                msg = text
        field = ".".join(([prefix] if prefix else []) + loc) or "<config>"
        got = e.get("input")  # a whole section (a cross-field check) is not echoed
        lines.append(f"{field}: {msg}" + ("" if isinstance(got, Mapping) else f" (got {got!r})"))
    return "invalid configuration:\n  " + "\n  ".join(lines)


_UNION_TAGS: set[str] = {"intersection", "highway", "intersection_dense"}


def _is_union_tag(loc: tuple, i: int) -> bool:
    """pydantic puts the tag of the ``scenario`` union into the path (``scenario.highway.x``)."""
    return i > 0 and loc[i - 1] == "scenario" and loc[i] in _UNION_TAGS


def _models_in(annotation: Any) -> list[type[BaseModel]]:
    """The pydantic models an annotation can hold (through unions and ``Annotated``)."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    return [m for arg in typing.get_args(annotation) for m in _models_in(arg)]


def _fields_at(model: type[BaseModel], loc: tuple) -> set[str]:
    """Field names of the model(s) found at error location ``loc`` below ``model``."""
    models = [model]
    for i, part in enumerate(loc):
        inner = [
            m
            for c in models
            if part in c.model_fields
            for m in _models_in(c.model_fields[part].annotation)
        ]
        if inner:
            models = inner
        elif not _is_union_tag(loc, i):
            return set()
    return {name for m in models for name in m.model_fields}


def parse_value(text: str) -> Any:
    """Parse one ``--set`` value as TOML (``[8, 11]``, ``3``, ``true``); bare words stay strings."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def parse_sets(items: Iterable[str]) -> dict[str, Any]:
    """Turn ``["scenario.n_cavs=2", ...]`` into a nested override dict."""
    out: dict[str, Any] = {}
    for item in items:
        if "=" not in item:
            raise ConfigError(f"--set expects key=value, got {item!r}")
        key, value = item.split("=", 1)
        node = out
        parts = key.strip().split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ConfigError(f"--set {key}: {part} is not a section")
        node[parts[-1]] = parse_value(value.strip())
    return out


def deep_merge(base: Mapping[str, Any], extra: Mapping[str, Any]) -> dict[str, Any]:
    """Recursive dict merge into fresh dicts (the inputs are never modified); ``extra`` wins."""
    out = {k: deep_merge(v, {}) if isinstance(v, Mapping) else v for k, v in base.items()}
    for key, value in extra.items():
        if isinstance(value, Mapping):
            out[key] = deep_merge(out[key] if isinstance(out.get(key), Mapping) else {}, value)
        else:
            out[key] = value
    return out


def read_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML config file; a missing or malformed file is a :class:`ConfigError`."""
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError as exc:
        raise ConfigError(f"config file not found: {path}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config file {path} is not valid TOML: {exc}") from exc


def validate(model: type[BaseModel], data: Mapping[str, Any], prefix: str = "") -> Any:
    """``model.model_validate(data)`` with errors turned into :class:`ConfigError`."""
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(exc, prefix, model)) from None
