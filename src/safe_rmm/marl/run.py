"""A training run in a folder: rollouts, updates, logs, checkpoints and resume.

Layout of ``out/``: ``config.json`` (resolved config), ``manifest.json`` (seed, versions, git
commit), ``log.jsonl`` (one row per episode, with its update's statistics and diagnostics:
:mod:`~safe_rmm.marl.diagnostics`), ``log.csv`` (the scalar columns of ``LOG_FIELDS``), ``tb/``
(TensorBoard: the episodes' returns under ``train/``, every statistic of an update under
``update/``), and
``checkpoints/``. Before the first update, every ``validate_every`` episodes and after the last,
the greedy policy plays the same ``validate_episodes`` held-out episodes
(:func:`validation_seeds`); their mean efficiency return goes to ``validation.csv`` and
TensorBoard, and the best policy so far is kept as ``checkpoints/best`` (what evaluation loads).
The initial policy takes part, so a run whose training never beats it keeps it.
``resume=True`` restarts from the newest checkpoint that verifies, truncates the logs to it,
and continues; the result equals that of an uninterrupted run.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from safe_rmm.marl import checkpoint
from safe_rmm.marl.config import TrainConfig
from safe_rmm.marl.executors import make_executor
from safe_rmm.marl.trainer import Learner

LOG_FIELDS = ("episode", "seed", "return", "efficiency_return", "collisions", "collided",
              "fallback_rate", "success", "steps", "kappa", "eps", "value_loss", "policy_loss",
              "q_loss", "reg", "entropy", "approx_kl", "kl_final", "clip_frac",
              "explained_variance", "explained_variance_after")


TRAINING_STREAM = 1  # spawn key of the training episodes; evaluation draws from the root
VALIDATION_STREAM = 2  # spawn key of the validation episodes
VALIDATION_FIELDS = ("episode", "efficiency_return", "return", "collisions", "fallback_rate",
                     "best")


def training_seed(seed: int, episode: int) -> int:
    """Seed of training episode ``episode`` of a run seeded ``seed``: a child stream of
    ``SeedSequence(seed)``, so that it never repeats an evaluation episode seed
    (:func:`~safe_rmm.eval.evaluate.episode_seeds` draws from the root; ``SeedSequence([seed,
    0])`` would have repeated the first of them)."""
    ss = np.random.SeedSequence(seed, spawn_key=(TRAINING_STREAM, episode))
    return int(ss.generate_state(1)[0])


def validation_seeds(seed: int, n: int) -> list[int]:
    """The ``n`` held-out episode seeds of every validation of a run seeded ``seed`` (their own
    child stream: neither training nor evaluation episodes)."""
    ss = np.random.SeedSequence(seed, spawn_key=(VALIDATION_STREAM,))
    return [int(x) for x in ss.generate_state(n)]


class TrainingRun:
    """Train one learner on episodes from ``env_fn`` (a picklable zero-argument factory).

    Args:
        dims: (obs_dim, state_dim, n_actions); eps_scale: (F,) see :class:`Learner`.
        fingerprint: identifies the configuration; checkpoints of another one are refused.
        meta: written once to ``manifest.json`` (seed, versions, commit, method...).
    """

    def __init__(self, cfg: TrainConfig, env_fn, out: str | Path, seed: int, dims, eps_scale,
                 fingerprint: str, meta: dict, gamma: float = 0.99,
                 progress: bool = True) -> None:
        self.cfg, self.env_fn, self.out, self.seed = cfg, env_fn, Path(out), seed
        self.fingerprint, self.meta, self.progress = fingerprint, meta, progress
        torch.set_num_threads(cfg.torch_threads)
        self.learner = Learner(cfg, *dims, eps_scale, seed, gamma)
        self.episode = 0
        self.best: dict | None = None  # {"episode", "efficiency_return"} of checkpoints/best

    # ------------------------------------------------------------- resume
    def restore(self) -> bool:
        """Load the newest good checkpoint; False when there is none."""
        found = checkpoint.latest_good(self.out / "checkpoints", self.fingerprint)
        if found is None:
            return False
        tensors, record = found
        learner = self.learner
        for name, module in learner.modules().items():
            sub = {k[len(name) + 1 :]: v for k, v in tensors.items() if k.startswith(name + ".")}
            module.load_state_dict(sub)
        for name, opt in learner.opt.items():
            checkpoint.restore_optimizer(f"opt_{name}", opt, tensors, record["optimizers"][name])
        learner.updates = record["updates"]
        self.episode = record["episode"]
        self.best = record.get("best")
        self._truncate_logs(self.episode)
        return True

    def _tensors(self) -> tuple[dict, dict]:
        tensors, opts = {}, {}
        for name, module in self.learner.modules().items():
            for k, v in module.state_dict().items():
                tensors[f"{name}.{k}"] = v.detach().clone().contiguous()
        for name, opt in self.learner.opt.items():
            t, meta = checkpoint.flatten_optimizer(f"opt_{name}", opt)
            tensors.update(t)
            opts[name] = meta
        return tensors, {"fingerprint": self.fingerprint, "updates": self.learner.updates,
                         "optimizers": opts}

    def _save(self) -> None:
        tensors, record = self._tensors()
        checkpoint.save(self.out / "checkpoints", self.episode, tensors,
                        {**record, "best": self.best}, self.cfg.keep_checkpoints)

    def _validate(self, executor, writer) -> None:
        """Play the validation episodes greedily; keep the policy as best when it beats the
        best so far (ties keep the earlier one)."""
        seeds = validation_seeds(self.seed, self.cfg.validate_episodes)
        weights = {k: v.clone() for k, v in self.learner.actor.state_dict().items()}
        results = executor.run(weights, seeds, self.learner.gamma, greedy=True)
        row = {"episode": self.episode}
        for k in ("efficiency_return", "return", "collisions", "fallback_rate"):
            row[k] = float(np.mean([r.stats[k] for r in results]))
            writer.add_scalar(f"validation/{k}", row[k], self.episode)
        better = self.best is None or row["efficiency_return"] > self.best["efficiency_return"]
        row["best"] = better
        if better:
            self.best = {"episode": self.episode, "efficiency_return": row["efficiency_return"]}
            tensors, record = self._tensors()
            checkpoint.save_best(self.out / "checkpoints", self.episode, tensors,
                                 {**record, "best": self.best})
        path = self.out / "validation.csv"
        new = not path.exists()
        with open(path, "a", newline="") as fh:
            w = csv.DictWriter(fh, VALIDATION_FIELDS)
            if new:
                w.writeheader()
            w.writerow(row)

    # ---------------------------------------------------------------- logs
    def _truncate_logs(self, episode: int) -> None:
        for name in ("log.jsonl", "log.csv"):
            path = self.out / name
            if not path.exists():
                continue
            lines = path.read_text().splitlines(keepends=True)
            keep = lines[: episode + (1 if name.endswith(".csv") else 0)]
            path.write_text("".join(keep))
        path = self.out / "validation.csv"
        if path.exists():
            lines = path.read_text().splitlines(keepends=True)
            keep = [ln for ln in lines[1:] if int(ln.split(",", 1)[0]) <= episode]
            path.write_text("".join(lines[:1] + keep))

    def _log(self, rows: list[dict], writer, update: dict) -> None:
        csv_path = self.out / "log.csv"
        new = not csv_path.exists()
        with open(self.out / "log.jsonl", "a") as js, open(csv_path, "a", newline="") as cf:
            w = csv.DictWriter(cf, LOG_FIELDS, extrasaction="ignore")
            if new:
                w.writeheader()
            for row in rows:
                js.write(json.dumps(row) + "\n")
                w.writerow(row)
                for k in ("return", "efficiency_return", "collisions", "fallback_rate"):
                    if k in row:
                        writer.add_scalar(f"train/{k}", row[k], row["episode"])
        for k, v in update.items():  # once per update, at its first episode
            writer.add_scalar(f"update/{k}", v, rows[0]["episode"])

    # ----------------------------------------------------------------- run
    def run(self, resume: bool = False) -> Path:
        """Train to ``cfg.episodes`` episodes; returns the run folder."""
        from torch.utils.tensorboard import SummaryWriter

        self.out.mkdir(parents=True, exist_ok=True)
        if not (resume and self.restore()):
            self.episode, self.best = 0, None
            self._truncate_logs(0)
            (self.out / "checkpoints" / "best.json").unlink(missing_ok=True)
        (self.out / "manifest.json").write_text(json.dumps(self.meta, indent=1))
        cfg, learner = self.cfg, self.learner
        executor = make_executor(self.env_fn, learner.actor_shape, cfg.workers, cfg.ray_address)
        writer = SummaryWriter(str(self.out / "tb"), purge_step=self.episode)
        bar = tqdm(total=cfg.episodes, initial=self.episode, desc="train",
                   disable=not self.progress)
        try:
            if cfg.validate_every and self.episode == 0:
                self._validate(executor, writer)  # the initial policy
            while self.episode < cfg.episodes:
                n = min(cfg.episodes_per_update, cfg.episodes - self.episode)
                seeds = [training_seed(self.seed, self.episode + k) for k in range(n)]
                weights = {k: v.clone() for k, v in learner.actor.state_dict().items()}
                results = executor.run(weights, seeds, learner.gamma)
                stats = learner.update(results, self.episode)
                rows = [{"episode": self.episode + k, "seed": r.seed, **r.stats, **stats}
                        for k, r in enumerate(results)]
                self._log(rows, writer, stats)
                self.episode += n
                bar.update(n)
                eff = np.mean([r.stats["efficiency_return"] for r in results])
                bar.set_postfix(eff=f"{eff:.2f}")
                if cfg.validate_every and (self.episode % cfg.validate_every < n
                                           or self.episode == cfg.episodes):
                    self._validate(executor, writer)
                if self.episode % cfg.checkpoint_every < n or self.episode == cfg.episodes:
                    self._save()
        finally:
            bar.close()
            writer.close()
            executor.close()
        return self.out
