"""``safe-rmm train``: train a learned method on a scenario into a run folder."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from safe_rmm.env.observation import n_features, noise_scale
from safe_rmm.eval.envspec import EnvSpec
from safe_rmm.marl.run import TrainingRun
from safe_rmm.methods import get_method
from safe_rmm.provenance import versions
from safe_rmm.settings import load_config


def method_config(method: str, scenario: str, config_file=None, sets=(), overrides=None):
    """The run config of ``method`` on ``scenario``: method defaults < file < overrides < sets."""
    m = get_method(method)
    return load_config(scenario, config_file, sets, overrides, base={"train": m.train})


def fingerprint(method: str, seed: int, cfg) -> str:
    """Identity of a training run: method, seed and the resolved config (workers excluded)."""
    data = cfg.model_dump(mode="json")
    data["train"].pop("workers", None)
    data["train"].pop("ray_address", None)
    blob = json.dumps({"method": method, "seed": seed, "config": data}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def train(method: str, cfg, seed: int, out, resume: bool = False, progress: bool = True) -> Path:
    """Train ``method`` with config ``cfg`` into ``out``; returns the run folder."""
    m = get_method(method)
    if not m.learned:
        raise ValueError(f"method {method!r} has no training (it is rule-based)")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    spec = EnvSpec(cfg, "none", m.controller)
    env = spec()
    dims = (n_features(cfg.observation), env.state_space.shape[0], env.n_actions)
    (out / "config.json").write_text(json.dumps(
        {"method": method, "seed": seed, "config": cfg.model_dump(mode="json")}, indent=1))
    meta = {"method": method, "scenario": cfg.scenario.name, "seed": seed,
            "fingerprint": fingerprint(method, seed, cfg), "versions": versions()}
    run = TrainingRun(cfg.train, spec, out, seed, dims, noise_scale(cfg.observation),
                      meta["fingerprint"], meta, gamma=cfg.env.gamma, progress=progress)
    return run.run(resume=resume)


def load_run(run_dir, which: str = "best"):
    """(method name, config, LearnedPolicy) of a trained run: its best validated checkpoint
    (``which="best"``, when the run validated), else its newest good one (``"last"``)."""
    from safe_rmm.config import validate
    from safe_rmm.marl import checkpoint
    from safe_rmm.marl.networks import Actor
    from safe_rmm.marl.policy import LearnedPolicy
    from safe_rmm.settings import Config

    run_dir = Path(run_dir)
    try:
        record = json.loads((run_dir / "config.json").read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise checkpoint.CheckpointError(f"{run_dir}: not a training run ({exc})") from None
    cfg = validate(Config, record["config"])
    fp = fingerprint(record["method"], record["seed"], cfg)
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
