"""Typed, validated configuration shared by every component and the CLI.

Each component's config lives beside it (``VehicleConfig`` in ``sim``, scenario configs in
``scenarios``, ...); this module holds the common base class, the top-level :class:`Config`, and the
loaders that fill it from defaults, a TOML file and ``--set key=value`` overrides. Every source goes
through the same pydantic validation, so an unknown key or a bad value fails at once with an error
that names the field (``scenario.hdv_speed_range: ...``).
"""

from __future__ import annotations

import tomllib
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, ValidationError


class ConfigError(ValueError):
    """An invalid configuration; the message names the offending field."""


class Frozen(BaseModel):
    """Base of every config record: immutable, unknown keys rejected, defaults validated."""

    model_config = ConfigDict(frozen=True, extra="forbid", validate_default=True)


def format_validation_error(err: ValidationError, prefix: str = "") -> str:
    """Render a pydantic error as ``field.path: message`` lines (union tags dropped)."""
    lines = []
    for e in err.errors():
        loc = [str(p) for p in e["loc"] if p not in _UNION_TAGS]
        field = ".".join(([prefix] if prefix else []) + loc) or "<config>"
        lines.append(f"{field}: {e['msg']} (got {e.get('input')!r})")
    return "invalid configuration:\n  " + "\n  ".join(lines)


_UNION_TAGS: set[str] = {"intersection", "highway"}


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
    """Recursive dict merge; values of ``extra`` win."""
    out = dict(base)
    for key, value in extra.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = deep_merge(out[key], value)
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
        raise ConfigError(format_validation_error(exc, prefix)) from None
