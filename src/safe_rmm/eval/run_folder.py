"""A training run folder's recorded settings: resume from them, refuse what would break them.

``config.json`` records ``{"method", "seed", "config"}`` of the run. ``safe-rmm train --out R
--resume`` takes everything from it; a flag that differs is refused naming the field and both
values, before anything in the folder is touched. Two fields may change on a resume:

* ``train.workers`` / ``train.ray_address`` (where rollouts run; results do not depend on it);
* ``train.episodes``, to a larger value: the run is *extended*. The episodes already trained
  keep the schedules of the old budget (the kappa and epsilon ramps of Safe-RMM and the linear
  learning rate are functions of ``episode / train.episodes``), and the extra validation at the
  old last episode can keep that policy as best; so an extended run equals a run trained for the
  new budget from the start exactly when neither matters: no budget-dependent schedule (Safe-MM,
  MCP, MP at the default constant learning rate) and an old budget that is a multiple of
  ``train.episodes_per_update``, with the best policy compared only from the new budget on.
  Otherwise it is a continuation of the shorter run, not a replay of the longer one.

An existing run folder is never overwritten without ``force`` (then its run files are deleted,
nothing else in the folder).
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from safe_rmm.config import ConfigError, validate
from safe_rmm.marl.config import without_retired
from safe_rmm.settings import Config

RUN_FILES = (
    "config.json",
    "manifest.json",
    "log.jsonl",
    "log.csv",
    "validation.csv",
    "tb",
    "checkpoints",
)
FREE_FIELDS = ("train.workers", "train.ray_address")  # may differ on a resume


def recorded(out: str | Path) -> dict | None:
    """The ``config.json`` record of the run in ``out`` (None when there is none)."""
    path = Path(out) / "config.json"
    if not path.exists():
        return None
    try:
        record = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ConfigError(f"{path}: unreadable run record ({exc})") from None
    if not isinstance(record, dict) or not {"method", "seed", "config"} <= record.keys():
        raise ConfigError(f"{path}: not a training run record (method, seed, config)")
    return {**record, "config": upgraded(record["config"])}


def upgraded(config: dict) -> dict:
    """A run's saved config in today's form: without the retired train fields at their retired
    values (:data:`~safe_rmm.marl.config.RETIRED_FIELDS`; another value stays, for the config
    to refuse), and one saved before the ``robustness`` section takes it from its
    ``barrier.epsilon`` (its other consumers' recorded bounds must agree, as
    :class:`~safe_rmm.settings.Config` checks)."""
    if isinstance(config.get("train"), dict):
        config = {**config, "train": without_retired(config["train"])}
    barrier = config.get("barrier")
    if "robustness" in config or not isinstance(barrier, dict) or "epsilon" not in barrier:
        return config
    return {**config, "robustness": {"epsilon": barrier["epsilon"]}}


def check_flag(name: str, given: Any, recorded_value: Any, out: Path) -> None:
    """Refuse ``--name given`` when the run in ``out`` recorded another value."""
    if given is not None and given != recorded_value:
        raise ConfigError(
            f"{name}: the run in {out} has {recorded_value!r}, this command "
            f"gives {given!r}; drop {name} to resume it, or start a new run"
        )


def flatten(data: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"a": {"b": 1}}`` -> ``{"a.b": 1}``."""
    out: dict[str, Any] = {}
    for key, value in data.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(flatten(value, name + "."))
        else:
            out[name] = value
    return out


def check_resume(record: dict, method: str, seed: int, cfg) -> None:
    """Refuse resuming ``record`` with another method, seed or config (every differing field
    named with both values); ``train.episodes`` may only grow."""
    out = "the run"
    check_flag("method", method, record["method"], out)
    check_flag("seed", seed, record["seed"], out)
    new = flatten(cfg.model_dump(mode="json"))
    # a field added after the run was saved has, in the run, what its config gives it now
    # (a default, or the robustness section its consumers' fields imply)
    saved = upgraded(record["config"])
    old = {**flatten(validate(Config, saved).model_dump(mode="json")), **flatten(saved)}
    lines = [
        f"{k}: the run has {old.get(k)!r}, this command gives {new.get(k)!r}"
        for k in sorted(old.keys() | new.keys())
        if k not in FREE_FIELDS and k != "train.episodes" and old.get(k) != new.get(k)
    ]
    before, after = old.get("train.episodes"), new.get("train.episodes")
    if after is not None and before is not None and after < before:
        lines.append(
            f"train.episodes: the run has {before}, this command gives {after} "
            "(a run can be extended, not shortened)"
        )
    if lines:
        raise ConfigError(
            "cannot resume: the settings differ from the run's (nothing was "
            "changed):\n  " + "\n  ".join(lines)
        )


def check_overwrite(out: Path, resume: bool, force: bool) -> None:
    """Refuse to start a run in a folder that holds files unless ``force``; with ``force``
    delete the run files there (``RUN_FILES``), leaving anything else."""
    if resume or not out.exists():
        return
    if not out.is_dir():
        raise ConfigError(f"{out}: exists and is not a directory")
    held = sorted(p.name for p in out.iterdir())
    if not held:
        return
    if not force:
        what = "a training run" if (out / "config.json").exists() else "files"
        raise ConfigError(
            f"{out} already holds {what} ({', '.join(held[:4])}"
            f"{', ...' if len(held) > 4 else ''}): --resume continues it, "
            "--force starts anew and deletes its logs and checkpoints"
        )
    for name in RUN_FILES:
        path = out / name
        if path.is_dir():
            shutil.rmtree(path)
        elif path.exists():
            path.unlink()
