"""Checkpoints: tensors as safetensors plus a JSON record, written atomically and verified.

``ckpt_000040.safetensors`` holds every tensor (networks, optimiser moments, value-norm stats);
``ckpt_000040.json`` holds the episode count, the run fingerprint, the optimiser hyper-parameters
and the sha256 of the tensor file. The JSON is written last, so a checkpoint exists only once both
files are complete. ``best.json`` and ``best_EPISODE.safetensors`` (:func:`save_best`) are the
same for the best validated policy; they are never pruned. Loading verifies the hash and the
fingerprint and refuses anything else with a :class:`CheckpointError`; nothing is half-loaded
(tensors are applied only after every check).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from safe_rmm.errors import CheckpointError
from safe_rmm.files import write_atomic, write_json

__all__ = ["CheckpointError", "best", "latest_good", "load", "save", "save_best"]


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def flatten_optimizer(prefix: str, opt: torch.optim.Optimizer) -> tuple[dict, dict]:
    """Optimiser state as named tensors, and its non-tensor part for the JSON record."""
    sd = opt.state_dict()
    tensors, scalars = {}, {}
    for idx, st in sd["state"].items():
        for key, val in st.items():
            if torch.is_tensor(val):
                tensors[f"{prefix}.{idx}.{key}"] = val.detach().clone().contiguous()
            else:
                scalars[f"{idx}.{key}"] = val
    return tensors, {"param_groups": sd["param_groups"], "scalars": scalars}


def restore_optimizer(prefix: str, opt: torch.optim.Optimizer, tensors: dict, meta: dict) -> None:
    state: dict = {}
    for name, val in tensors.items():
        if name.startswith(prefix + "."):
            idx, key = name[len(prefix) + 1 :].split(".", 1)
            state.setdefault(int(idx), {})[key] = val
    for name, val in meta["scalars"].items():
        idx, key = name.split(".", 1)
        state.setdefault(int(idx), {})[key] = val
    opt.load_state_dict({"state": state, "param_groups": meta["param_groups"]})


def _write(st_path: Path, js: Path, episode: int, tensors: dict, record: dict) -> Path:
    """The tensors to ``st_path``, then the record ``js`` with the episode and their sha256."""
    st_path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(st_path, lambda p: save_file(tensors, str(p)))
    record = {**record, "episode": episode, "sha256": _sha256(st_path), "tensors": st_path.name}
    write_json(js, record)
    return js


def save(folder: Path, episode: int, tensors: dict, record: dict, keep: int) -> Path:
    """Write checkpoint ``episode`` into ``folder``; keep only the newest ``keep``."""
    base = Path(folder) / f"ckpt_{episode:06d}"
    js = _write(
        base.with_suffix(".safetensors"), base.with_suffix(".json"), episode, tensors, record
    )
    for old in sorted(folder.glob("ckpt_*.json"))[:-keep]:
        old.unlink(missing_ok=True)
        old.with_suffix(".safetensors").unlink(missing_ok=True)
    return js


def load(json_path: Path, fingerprint: str | tuple[str, ...]) -> tuple[dict, dict]:
    """Read and verify one checkpoint; returns (tensors, record) or raises CheckpointError.
    ``fingerprint``: the run identity the record must carry (or a tuple of accepted ones)."""
    accepted = (fingerprint,) if isinstance(fingerprint, str) else tuple(fingerprint)
    try:
        record = json.loads(Path(json_path).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise CheckpointError(f"{json_path}: unreadable checkpoint record ({exc})") from None
    st_path = Path(json_path).with_name(record.get("tensors", ""))
    if not st_path.is_file():
        raise CheckpointError(f"{json_path}: tensor file {st_path.name} is missing")
    if _sha256(st_path) != record.get("sha256"):
        raise CheckpointError(f"{st_path}: sha256 mismatch, the file is corrupt")
    if record.get("fingerprint") not in accepted:
        raise CheckpointError(
            f"{json_path}: checkpoint belongs to a different run configuration "
            f"(fingerprint {record.get('fingerprint')!r}, this run {accepted[0]!r})"
        )
    try:
        tensors = load_file(str(st_path))
    except (SafetensorError, OSError) as exc:
        raise CheckpointError(f"{st_path}: cannot read tensors ({exc})") from None
    return tensors, record


def save_best(folder: Path, episode: int, tensors: dict, record: dict) -> Path:
    """Write (or replace) the best validated checkpoint of ``folder``: ``best.json`` refers to
    ``best_EPISODE.safetensors``, so a crash leaves the old pair or the new one, never a mix."""
    folder = Path(folder)
    st_path = folder / f"best_{episode:06d}.safetensors"
    js = _write(st_path, folder / "best.json", episode, tensors, record)
    for old in folder.glob("best_*.safetensors"):
        if old != st_path:
            old.unlink(missing_ok=True)
    return js


def best(folder: Path, fingerprint: str | tuple[str, ...]) -> tuple[dict, dict] | None:
    """The best validated checkpoint of ``folder`` (verified), or None when there is none."""
    js = Path(folder) / "best.json"
    return load(js, fingerprint) if js.exists() else None


def latest_good(folder: Path, fingerprint: str | tuple[str, ...]) -> tuple[dict, dict] | None:
    """The newest checkpoint in ``folder`` that verifies, or None; reasons for skipped ones
    are raised only when every checkpoint fails (so a corrupt newest falls back to older)."""
    errors = []
    for js in sorted(Path(folder).glob("ckpt_*.json"), reverse=True):
        try:
            return load(js, fingerprint)
        except CheckpointError as exc:
            errors.append(str(exc))
    if errors:
        raise CheckpointError("no usable checkpoint:\n  " + "\n  ".join(errors))
    return None
