"""Files written whole: a reader (or a run interrupted while writing) sees the old file or the
new one, never a part.

:func:`write_atomic` writes to ``NAME.tmp`` beside the target, flushes it to disk and renames it
over the target (``os.replace``, atomic on one file system); :func:`write_json` is the same for
a JSON document. Every record a later command reads back (results, checkpoints, searches,
reproduce parts) is written this way.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path


def write_atomic(path: Path, write: Callable[[Path], object]) -> Path:
    """Call ``write(tmp)`` on ``path``'s temporary sibling, sync it and rename it to ``path``;
    if ``write`` raises, ``path`` is as it was and the temporary file is removed."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    try:
        write(tmp)
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)  # a failed write leaves the old file and nothing beside it
    return path


def write_json(path: Path, payload: object, indent: int | None = 1) -> Path:
    """:func:`write_atomic` of ``json.dumps(payload, indent=indent)``."""
    text = json.dumps(payload, indent=indent)
    return write_atomic(path, lambda tmp: tmp.write_text(text))
