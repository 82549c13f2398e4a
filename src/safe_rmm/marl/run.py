"""A training run in a folder: rollouts, updates, validation, checkpoints and resume.

Layout of ``out/``: ``config.json`` (resolved config), ``manifest.json`` (seed, versions, git
commit), ``log.jsonl`` (one row per episode, with its update's statistics and diagnostics:
:mod:`~safe_rmm.marl.diagnostics`), ``log.csv`` (its scalar columns), ``validation.csv`` (these
logs: :mod:`~safe_rmm.marl.run_logs`), ``tb/`` (TensorBoard: the episodes' returns under
``train/``, every statistic of an update under ``update/``), and ``checkpoints/``. Before the
first update, every ``validate_every`` episodes and after the last, the greedy policy plays the
same ``validate_episodes`` held-out episodes (:func:`~safe_rmm.marl.run_seeds.validation_seeds`;
the training episodes' seeds are :func:`~safe_rmm.marl.run_seeds.training_seed`); their mean
efficiency return goes to ``validation.csv`` and TensorBoard, and the best policy so far is kept
as ``checkpoints/best`` (what evaluation loads).
The initial policy takes part, so a run whose training never beats it keeps it. With
``train.imitate``, the initial policy is a clone of that teacher (:mod:`~safe_rmm.marl.
imitation`, fitted before anything else; its figures in ``imitation.json``).
``resume=True`` restarts from the newest checkpoint that verifies, truncates the logs to it,
and continues; the result equals that of an uninterrupted run. SIGINT/SIGTERM stop the run at
the next safe point with a checkpoint (:meth:`TrainingRun.run`).
"""

from __future__ import annotations

import signal
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from safe_rmm.errors import Interrupted, SolveInterrupted
from safe_rmm.files import write_json
from safe_rmm.marl import checkpoint, imitation
from safe_rmm.marl.config import TrainConfig
from safe_rmm.marl.executors import make_executor
from safe_rmm.marl.run_logs import append_log, append_validation, truncate_logs
from safe_rmm.marl.run_seeds import imitation_seeds, training_seed, validation_seeds
from safe_rmm.marl.trainer import Learner
from safe_rmm.stop import StopSignals


class TrainingRun:
    """Train one learner on episodes from ``env_fn`` (a picklable zero-argument factory).

    Args:
        dims: (obs_dim, state_dim, n_actions); eps_scale: (F,) see :class:`Learner`.
        fingerprint: identifies the run; written into every checkpoint.
        files: JSON records written into the folder (``config.json``, ``manifest.json``) once
            the checkpoint to resume from has been verified, never before.
        accept: the identities of checkpoints this run may resume from (default: fingerprint).
        teacher_fn: ``teacher_fn(env)`` -> the policy ``train.imitate`` names (picklable; needed
            only with ``train.imitate``).
    """

    def __init__(
        self,
        cfg: TrainConfig,
        env_fn,
        out: str | Path,
        seed: int,
        dims,
        eps_scale,
        fingerprint: str,
        files: dict,
        gamma: float = 0.99,
        progress: bool = True,
        accept: tuple[str, ...] = (),
        teacher_fn=None,
    ) -> None:
        if cfg.imitate and teacher_fn is None:
            raise ValueError(f"train.imitate = {cfg.imitate!r} needs a teacher_fn")
        self.cfg, self.env_fn, self.out, self.seed = cfg, env_fn, Path(out), seed
        self.teacher_fn = teacher_fn
        self.fingerprint, self.files, self.progress = fingerprint, files, progress
        self.accept = accept or (fingerprint,)
        torch.set_num_threads(cfg.torch_threads)
        self.learner = Learner(cfg, *dims, eps_scale, seed, gamma)
        self.episode = 0
        self.best: dict | None = None  # {"episode", "efficiency_return"} of checkpoints/best
        self.due_validation = False  # a validation of self.episode is still to be played
        self.due_save = False

    # ------------------------------------------------------------- resume
    def restore(self) -> bool:
        """Load the newest good checkpoint; False when there is none."""
        found = checkpoint.latest_good(self.out / "checkpoints", self.accept)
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
        self.due_validation = bool(record.get("validation_due", False))
        truncate_logs(self.out, self.episode)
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
        return tensors, {
            "fingerprint": self.fingerprint,
            "updates": self.learner.updates,
            "optimizers": opts,
        }

    def _save(self) -> None:
        tensors, record = self._tensors()
        checkpoint.save(
            self.out / "checkpoints",
            self.episode,
            tensors,
            {**record, "best": self.best, "validation_due": self.due_validation},
            self.cfg.keep_checkpoints,
        )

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
            checkpoint.save_best(
                self.out / "checkpoints", self.episode, tensors, {**record, "best": self.best}
            )
        append_validation(self.out, row)

    # ----------------------------------------------------------------- run
    def run(self, resume: bool = False) -> Path:
        """Train to ``cfg.episodes`` episodes; returns the run folder.

        SIGINT or SIGTERM stop it at the next safe point (after the update in progress, or
        at once when a solver was interrupted: that batch is discarded and replayed on resume,
        so the result still equals the uninterrupted run's): a checkpoint is written and
        :class:`~safe_rmm.errors.Interrupted` says how to resume.
        """
        from torch.utils.tensorboard import SummaryWriter

        resumed = resume and self.restore()
        if not resumed:
            self.episode, self.best = 0, None
            self.due_validation = bool(self.cfg.validate_every)
            truncate_logs(self.out, 0)
            (self.out / "checkpoints" / "best.json").unlink(missing_ok=True)
        self.out.mkdir(parents=True, exist_ok=True)
        for name, record in self.files.items():
            write_json(self.out / name, record)
        cfg = self.cfg
        if not resumed and cfg.imitate:
            self._imitate()
        if self.episode >= cfg.episodes and not self.due_validation:
            print(
                f"{self.out}: already complete ({self.episode} of {cfg.episodes} episodes); "
                "nothing to do (--episodes N --resume with a larger N extends it)"
            )
            return self.out
        executor = make_executor(
            self.env_fn, self.learner.actor_shape, cfg.workers, cfg.ray_address
        )
        writer = SummaryWriter(str(self.out / "tb"), purge_step=self.episode)
        bar = tqdm(total=cfg.episodes, initial=self.episode, disable=not self.progress)
        prefix = f"resumed@{self.episode} " if resumed else ""
        try:
            with StopSignals() as stop:
                self._loop(executor, writer, bar, stop, prefix)
        finally:
            bar.close()
            writer.close()
            executor.close()
        return self.out

    def _imitate(self) -> None:
        """Fit the actor to the teacher's episodes; the clone becomes the initial policy."""
        learner, cfg = self.learner, self.cfg
        env = self.env_fn()
        seeds = imitation_seeds(self.seed, cfg.imitate_episodes)
        results = imitation.teacher_episodes(
            env, self.teacher_fn(env), learner.actor, seeds, learner.gamma
        )
        stats = imitation.fit(learner.actor, results, cfg.imitate_epochs)
        learner.actor_init.load_state_dict(learner.actor.state_dict())
        record = {"teacher": cfg.imitate, "episodes": len(seeds), **stats}
        write_json(self.out / "imitation.json", record)
        if self.progress:
            recall = stats["imitation_recall"]
            rarest = min(recall, key=recall.__getitem__)
            print(
                f"imitated {cfg.imitate} on {stats['imitation_rows']} decisions of "
                f"{len(seeds)} episodes: accuracy {stats['imitation_accuracy']:.3f}, "
                f"lowest recall {recall[rarest]:.3f} (action {rarest})"
            )

    def _loop(self, executor, writer, bar, stop: StopSignals, prefix: str) -> None:
        cfg = self.cfg
        while True:
            if self.due_validation:
                bar.set_description(f"{prefix}validate ({cfg.validate_episodes} episodes)")
                self._guarded(stop, self._validate, executor, writer)
                self.due_validation = False
            if self.due_save:
                self._save()
                self.due_save = False
            if stop.signum:
                self._interrupted(stop.signum)
            if self.episode >= cfg.episodes:
                return
            bar.set_description(f"{prefix}train")
            self._guarded(stop, self._batch, executor, writer, bar)

    def _batch(self, executor, writer, bar) -> None:
        """Play one batch of episodes and update on it; schedule validation and checkpoint."""
        cfg, learner = self.cfg, self.learner
        n = min(cfg.episodes_per_update, cfg.episodes - self.episode)
        seeds = [training_seed(self.seed, self.episode + k) for k in range(n)]
        weights = {k: v.clone() for k, v in learner.actor.state_dict().items()}
        results = executor.run(weights, seeds, learner.gamma)
        stats = learner.update(results, self.episode)
        rows = [
            {"episode": self.episode + k, "seed": r.seed, **r.stats, **stats}
            for k, r in enumerate(results)
        ]
        append_log(self.out, rows, writer, stats)
        self.episode += n
        bar.update(n)
        bar.set_postfix(eff=f"{np.mean([r.stats['efficiency_return'] for r in results]):.2f}")
        last = self.episode == cfg.episodes
        self.due_validation = bool(cfg.validate_every) and (
            self.episode % cfg.validate_every < n or last
        )
        self.due_save = self.episode % cfg.checkpoint_every < n or last

    def _guarded(self, stop: StopSignals, step, *args) -> None:
        """Run ``step``; an interrupted solve (or a failure after a stop signal, e.g. of a
        worker that got the terminal's SIGINT too) stops the run with nothing of it kept."""
        try:
            step(*args)
        except (SolveInterrupted, KeyboardInterrupt):
            self._interrupted(stop.signum or signal.SIGINT)
        except Exception:
            if not stop.signum:
                raise
            self._interrupted(stop.signum)

    def _interrupted(self, signum: int) -> None:
        """Write a checkpoint of the last completed update and raise :class:`Interrupted`."""
        self._save()
        raise Interrupted(
            f"{signal.Signals(signum).name}: stopped at episode {self.episode} of "
            f"{self.cfg.episodes}; checkpoint written. Resume with:\n"
            f"  safe-rmm train --out {self.out} --resume",
            int(signum),
        )
