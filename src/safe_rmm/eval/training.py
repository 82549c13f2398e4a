"""``safe-rmm train``: train a learned method on a scenario into a run folder."""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

from safe_rmm.baselines.scripted import SCRIPTED
from safe_rmm.config import ConfigError, Frozen, validate
from safe_rmm.control.barrier_config import LATER_FIELDS as LATER_BARRIER
from safe_rmm.control.barrier_config import BarrierConfig
from safe_rmm.env.noise import LATER_FIELDS as LATER_NOISE
from safe_rmm.env.noise import NoiseConfig
from safe_rmm.env.observation import n_features, noise_scale
from safe_rmm.eval.envspec import EnvSpec
from safe_rmm.eval.run_folder import (
    check_flag,
    check_overwrite,
    check_resume,
    recorded,
    upgraded,
)
from safe_rmm.marl.config import LATER_FIELDS as LATER_TRAIN
from safe_rmm.marl.config import TrainConfig, with_retired
from safe_rmm.marl.run import TrainingRun
from safe_rmm.methods import get_method
from safe_rmm.provenance import versions
from safe_rmm.settings import Config, load_config


def method_config(method: str, scenario: str | None, config_file=None, sets=(), overrides=None):
    """The run config of ``method`` on ``scenario``: method defaults < file < overrides < sets."""
    m = get_method(method)
    return load_config(scenario, config_file, sets, overrides, base={"train": m.train})


def fingerprint(method: str, seed: int, cfg) -> str:
    """Identity of a training run and its budget: method, seed and the resolved config (workers
    excluded). What ``reproduce`` keys its cells on; checkpoints carry :func:`run_key`."""
    return _digest(method, seed, cfg, ("workers", "ray_address"))


def run_key(method: str, seed: int, cfg) -> str:
    """Identity of a training run regardless of its budget (``train.episodes`` excluded too),
    so that a run can be extended; written into every checkpoint."""
    return _digest(method, seed, cfg, ("workers", "ray_address", "episodes"))


def accepted_keys(method: str, seed: int, cfg) -> tuple[str, str]:
    """The checkpoint identities a run accepts: :func:`run_key`, and :func:`fingerprint` of
    runs written before checkpoints carried the key."""
    return run_key(method, seed, cfg), fingerprint(method, seed, cfg)


def _digest(method: str, seed: int, cfg, drop: tuple[str, ...]) -> str:
    """sha256 of method, seed and the config less ``drop`` (train fields) and what no learned
    method reads: the rule policy's and the simple controller's sections, the ``robustness``
    section (added later; its values are in the fields of its consumers, ``barrier.epsilon``
    holding all four), the fields added later at their defaults left out and the retired ones
    put back (:func:`hashed`)."""
    data = hashed(cfg.model_dump(mode="json"))
    for section in ("rule", "simple", "robustness"):
        data.pop(section, None)
    for name in drop:
        data["train"].pop(name, None)
    blob = json.dumps({"method": method, "seed": seed, "config": data}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


LATER: dict[str, tuple[type[Frozen], tuple[str, ...]]] = {
    "train": (TrainConfig, LATER_TRAIN),
    "noise": (NoiseConfig, LATER_NOISE),
    "barrier": (BarrierConfig, LATER_BARRIER),
}
"""Per section: its config class and the fields added after runs were saved."""

CELL_LATER = ("noise",)
"""The sections of :data:`LATER` whose fields ``reproduce``'s cell keys leave out: the training
section's later fields were already in the keys of the cells saved before the noise section's
(those of docs/reference, 049c2b2), so they stay in."""


def without_later(data: dict, sections: tuple[str, ...] = tuple(LATER)) -> dict:
    """A config dump (``model_dump(mode="json")``, modified in place and returned) without the
    fields of :data:`LATER` in ``sections`` that hold their defaults: what identifies a run or
    a cell stays what it was before those fields existed."""
    for section, (model, names) in LATER.items():
        if section not in sections:
            continue
        for name in names:
            default = model.model_fields[name].default
            if section in data and data[section].get(name) == _json(default):
                data[section].pop(name)
    return data


def hashed(data: dict, sections: tuple[str, ...] = tuple(LATER)) -> dict:
    """A config dump as run and cell identities hash it (modified in place and returned): the
    later fields of ``sections`` at their defaults left out (:func:`without_later`), the
    retired train fields put back at their retired values
    (:data:`~safe_rmm.marl.config.RETIRED_FIELDS`)."""
    data = without_later(data, sections)
    if "train" in data:
        data["train"] = with_retired(data["train"])
    return data


def _json(value):
    return list(value) if isinstance(value, tuple) else value


def resolve_training(
    out,
    method: str | None,
    scenario: str | None,
    seed: int | None,
    config_file=None,
    sets=(),
    resume: bool = False,
):
    """(method, config, seed) of ``safe-rmm train``: with ``resume`` and a run in ``out``, the
    run's recorded ones, and any flag given must agree (refused naming it and both values);
    otherwise the method's defaults < file < sets (scenario intersection and seed 0 unless
    given)."""
    record = recorded(out) if resume else None
    if record is None:
        if method is None:
            where = f"{out} holds no run to resume; " if resume else ""
            raise ConfigError(f"--method: required ({where}choose from the learned methods)")
        return (
            method,
            method_config(method, scenario, config_file, sets),
            0 if seed is None else seed,
        )
    check_flag("--method", method, record["method"], out)
    check_flag("--seed", seed, record["seed"], out)
    name = record["config"].get("scenario", {}).get("name")
    check_flag("--scenario", scenario, name, out)
    cfg = load_config(name, config_file, sets, base=record["config"])
    return record["method"], cfg, record["seed"]


def train(
    method: str,
    cfg,
    seed: int,
    out,
    resume: bool = False,
    force: bool = False,
    progress: bool = True,
) -> Path:
    """Train ``method`` with config ``cfg`` into ``out``; returns the run folder.

    Every check runs before the folder is touched: an existing run is refused without
    ``resume`` or ``force`` (:func:`~safe_rmm.eval.run_folder.check_overwrite`), a resume with
    settings other than the run's is refused naming each field, and the checkpoint to resume
    from is verified; only then are ``config.json`` and ``manifest.json`` (re)written.
    """
    m = get_method(method)
    if not m.learned:
        raise ValueError(f"method {method!r} has no training (it is rule-based)")
    tutor = teacher(cfg)
    out = Path(out)
    record = recorded(out) if resume else None
    if record is not None:
        check_resume(record, method, seed, cfg)
    check_overwrite(out, resume, force)
    spec = EnvSpec(cfg, "none", m.controller)
    env = spec()
    dims = (n_features(cfg.observation), env.state_space.shape[0], env.n_actions)
    key = run_key(method, seed, cfg)
    accept = [key, fingerprint(method, seed, cfg)]
    if record is not None:
        accept.append(fingerprint(method, seed, validate(Config, record["config"])))
    files = {
        "config.json": {"method": method, "seed": seed, "config": cfg.model_dump(mode="json")},
        "manifest.json": {
            "method": method,
            "scenario": cfg.scenario.name,
            "seed": seed,
            "fingerprint": key,
            "versions": versions(),
        },
    }
    run = TrainingRun(
        cfg.train,
        spec,
        out,
        seed,
        dims,
        noise_scale(cfg.observation),
        key,
        files,
        gamma=cfg.env.gamma,
        progress=progress,
        accept=tuple(accept),
        teacher_fn=tutor,
    )
    return run.run(resume=resume)


@dataclass(frozen=True)
class Teacher:
    """The scripted policy ``name`` as a teacher factory: ``Teacher(name)(env)``."""

    name: str

    def __call__(self, env):
        return SCRIPTED[self.name](env)


def teacher(cfg) -> Teacher | None:
    """The teacher ``train.imitate`` names (a scripted policy), or None; an unknown name is
    refused naming the field."""
    name = cfg.train.imitate
    if not name:
        return None
    if name not in SCRIPTED:
        raise ConfigError(
            f"train.imitate: unknown teacher {name!r}; choose from {', '.join(sorted(SCRIPTED))}"
        )
    return Teacher(name)


def load_run(run_dir, which: str = "best"):
    """(method name, config, LearnedPolicy) of a trained run: its best validated checkpoint
    (``which="best"``, when the run validated), else its newest good one (``"last"``)."""
    from safe_rmm.marl import checkpoint
    from safe_rmm.marl.networks import Actor
    from safe_rmm.marl.policy import LearnedPolicy

    run_dir = Path(run_dir)
    try:
        record = json.loads((run_dir / "config.json").read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise checkpoint.CheckpointError(f"{run_dir}: not a training run ({exc})") from None
    cfg = validate(Config, upgraded(record["config"]))
    fp = accepted_keys(record["method"], record["seed"], cfg)
    found = checkpoint.best(run_dir / "checkpoints", fp) if which == "best" else None
    found = found or checkpoint.latest_good(run_dir / "checkpoints", fp)
    if found is None:
        raise checkpoint.CheckpointError(f"{run_dir}: no checkpoint yet")
    tensors, ck = found
    env = EnvSpec(cfg, "none", "simple")()
    actor = Actor(n_features(cfg.observation), env.n_actions, cfg.train.hidden)
    actor.load_state_dict({k[6:]: v for k, v in tensors.items() if k.startswith("actor.")})
    policy = LearnedPolicy(actor)
    policy.checkpoint = f"{'best' if ck['tensors'].startswith('best') else 'last'}@{ck['episode']}"
    return record["method"], cfg, policy
