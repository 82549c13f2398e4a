"""Evaluate a high-level policy under a named controller, and write ``results.json``."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from safe_rmm.config import ConfigError
from safe_rmm.eval.envspec import EnvSpec
from safe_rmm.eval.evaluate import episode_seeds, summarise
from safe_rmm.eval.policies import PolicySpec
from safe_rmm.eval.pool import run_tasks
from safe_rmm.files import write_json
from safe_rmm.provenance import versions
from safe_rmm.settings import Config


@dataclass(frozen=True)
class Job:
    """One evaluation: ``policy`` over ``controller`` with ``cfg``, one cell per noise model,
    on the episode seeds of ``seed`` (identical for every job); ``labels`` go into each cell."""

    cfg: Config
    noises: tuple[str, ...]
    policy: PolicySpec
    controller: str
    episodes: int
    seed: int
    labels: dict
    export: str | None = None

    def tasks(self) -> list[tuple]:
        seeds = episode_seeds(self.seed, self.episodes)
        if self.export is None:
            return [
                (EnvSpec(self.cfg, noise, self.controller), self.policy, s)
                for noise in self.noises
                for s in seeds
            ]
        return [
            (EnvSpec(self.cfg, noise, self.controller), self.policy, s, self.export_prefix(noise))
            for noise in self.noises
            for s in seeds
        ]

    def export_prefix(self, noise: str) -> str:
        """``DIR/<scenario>_<noise>_<method or policy>_<controller>`` (then ``_<seed>.npz``)."""
        label = self.labels.get("method") or self.labels.get("policy") or self.policy.kind
        return str(
            Path(self.export) / f"{self.cfg.scenario.name}_{noise}_{label}_{self.controller}"
        )

    def cells(self, records: list) -> list[dict]:
        out, n = [], self.episodes
        for k, noise in enumerate(self.noises):
            labels = {
                "scenario": self.cfg.scenario.name,
                "noise": noise,
                **self.labels,
                "controller": self.controller,
                "backend": self.cfg.env.backend,
                "action_set": self.cfg.planner.action_set,
            }
            out.append(summarise(records[k * n : (k + 1) * n], **labels))
        return out


def run_jobs(
    jobs: list[Job],
    workers: int = 1,
    progress: bool = True,
    ray_address: str | None = None,
    desc: str = "eval",
) -> list[list[dict]]:
    """Every job's cells, all episodes in one pool (or on Ray) so the workers stay busy."""
    tasks = [job.tasks() for job in jobs]
    flat = [t for ts in tasks for t in ts]
    records = run_tasks(flat, workers, progress, desc=desc, ray_address=ray_address)
    out, at = [], 0
    for job, ts in zip(jobs, tasks, strict=True):
        out.append(job.cells(records[at : at + len(ts)]))
        at += len(ts)
    return out


def evaluate(
    cfg,
    noises: list[str],
    policy: PolicySpec,
    controller: str,
    episodes: int,
    seed: int,
    labels: dict,
    progress: bool = True,
    workers: int = 1,
    ray_address: str | None = None,
    export: str | None = None,
) -> list[dict]:
    """One cell per noise model; the same episode seeds for every noise, policy and controller.

    ``labels`` (policy, method, ...) go into each cell; episodes run on ``workers`` processes,
    or on the Ray cluster at ``ray_address`` (same records either way). ``export``: a folder
    for every episode's trajectories (:mod:`safe_rmm.eval.export`; built-in backend only).
    """
    if export is not None and cfg.env.backend != "builtin":
        raise ConfigError("--export-trajectories: only the builtin backend records substeps")
    job = Job(cfg, tuple(noises), policy, controller, episodes, seed, labels, export)
    return run_jobs(
        [job], workers, progress, ray_address, desc=f"{cfg.scenario.name} {controller}"
    )[0]


def write_results(out_dir, cells: list[dict], cfg) -> Path:
    """Write ``out_dir/results.json`` with the cells, the resolved config and the versions."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    payload = {"cells": cells, "config": cfg.model_dump(mode="json"), "versions": versions()}
    return write_json(out / "results.json", payload)
