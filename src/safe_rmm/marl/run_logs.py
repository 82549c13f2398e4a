"""The logs in a training run's folder: ``log.jsonl``, ``log.csv`` and ``validation.csv``.

``log.jsonl`` has one row per episode, with its update's statistics and diagnostics
(:mod:`~safe_rmm.marl.diagnostics`), ``log.csv`` the scalar columns of those rows
(:data:`LOG_FIELDS`), and ``validation.csv`` one row per validation of the greedy policy
(:data:`VALIDATION_FIELDS`). :func:`append_log` and :func:`append_validation` add rows as the
run goes; :func:`truncate_logs` cuts all three back to a checkpoint when a run resumes.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

from safe_rmm.files import write_atomic

LOG_FIELDS = (
    "episode",
    "seed",
    "return",
    "efficiency_return",
    "collisions",
    "collided",
    "fallback_rate",
    "success",
    "steps",
    "kappa",
    "eps",
    "value_loss",
    "policy_loss",
    "q_loss",
    "reg",
    "entropy",
    "approx_kl",
    "kl_final",
    "clip_frac",
    "explained_variance",
    "explained_variance_after",
    "kl_to_init",
    "greedy_as_init",
)

VALIDATION_FIELDS = (
    "episode",
    "efficiency_return",
    "return",
    "collisions",
    "fallback_rate",
    "best",
)


def truncate_logs(out: Path, episode: int) -> None:
    """Cut the logs in ``out`` back to the first ``episode`` episodes (and the validations
    up to episode ``episode``): the logs of the checkpoint a resumed run starts from."""
    for name in ("log.jsonl", "log.csv"):
        path = out / name
        if not path.exists():
            continue
        lines = path.read_text().splitlines(keepends=True)
        keep = lines[: episode + (1 if name.endswith(".csv") else 0)]
        _rewrite(path, "".join(keep))
    path = out / "validation.csv"
    if path.exists():
        lines = path.read_text().splitlines(keepends=True)
        keep = [ln for ln in lines[1:] if int(ln.split(",", 1)[0]) <= episode]
        _rewrite(path, "".join(lines[:1] + keep))


def _rewrite(path: Path, text: str) -> None:
    """Replace ``path``'s content whole (an interrupted resume keeps the old logs)."""
    write_atomic(path, lambda tmp: tmp.write_text(text))


def append_log(out: Path, rows: list[dict], writer, update: dict) -> None:
    """Append one update's episode ``rows`` to ``out/log.jsonl`` and ``out/log.csv`` (its
    header first when new), their returns to TensorBoard ``writer`` under ``train/`` and the
    update's statistics ``update`` under ``update/``, at its first episode."""
    csv_path = out / "log.csv"
    new = not csv_path.exists()
    with open(out / "log.jsonl", "a") as js, open(csv_path, "a", newline="") as cf:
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


def append_validation(out: Path, row: dict) -> None:
    """Append one validation's ``row`` (:data:`VALIDATION_FIELDS`) to ``out/validation.csv``,
    its header first when new."""
    path = out / "validation.csv"
    new = not path.exists()
    with open(path, "a", newline="") as fh:
        w = csv.DictWriter(fh, VALIDATION_FIELDS)
        if new:
            w.writeheader()
        w.writerow(row)
