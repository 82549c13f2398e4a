"""What a run records about itself: package versions and the git commit."""

from __future__ import annotations

import platform
import subprocess
from importlib import metadata
from pathlib import Path

PACKAGES = (
    "safe-rmm",
    "numpy",
    "numba",
    "scipy",
    "osqp",
    "casadi",
    "pettingzoo",
    "gymnasium",
    "pydantic",
    "torch",
)


def versions() -> dict[str, str]:
    """Versions of Python, the platform and the key packages (those installed)."""
    out = {"python": platform.python_version(), "platform": platform.platform()}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    out["git_commit"] = git_commit()
    return out


def git_commit() -> str:
    """HEAD of the source checkout (with ``-dirty`` when it has local changes), or 'unknown'."""
    root = Path(__file__).resolve().parents[2]
    try:
        head = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=5,
            check=True,
        ).stdout.strip()
        status = ["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"]
        dirty = subprocess.run(status, capture_output=True, text=True, timeout=5).stdout.strip()
        return head + ("-dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"
