"""Same-run A/B timing of two source trees of ``safe_rmm`` (e.g. a baseline and the working tree).

A benchmark script with a ``--worker OUT`` mode (measure once, write JSON to OUT) is run in fresh
subprocesses whose ``PYTHONPATH`` puts one tree's ``src`` first, alternating the trees in ABBA
order for ``repeats`` rounds so that both see the same machine load. Every worker pins itself to
one core. A baseline tree can be made from any commit, e.g. the working tree with the
controller's files reverted::

    mkdir -p /tmp/base && cp -r src /tmp/base/ && git show REV:src/safe_rmm/control/mpc.py \\
        > /tmp/base/src/safe_rmm/control/mpc.py      # ... for each file to compare

or a whole commit's ``src`` (:func:`tree_at`, the benchmarks' ``--baseline-rev REV``).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from importlib import metadata
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def tree_at(rev: str) -> Path:
    """The ``src`` folder of git revision ``rev`` of this repository, exported to a temporary
    folder (``git archive``); the benchmarks' ``--baseline-rev``."""
    dest = Path(tempfile.mkdtemp(prefix=f"safe_rmm_{rev[:12]}_"))
    archive = subprocess.run(
        ["git", "-C", str(ROOT), "archive", rev, "src"], check=True, capture_output=True
    ).stdout
    subprocess.run(["tar", "-x", "-C", str(dest)], input=archive, check=True)
    return dest / "src"


def load_text() -> str:
    """The machine's load average (1, 5, 15 min) and core count, for every printed figure."""
    one, five, fifteen = os.getloadavg()
    return f"load average {one:.2f}, {five:.2f}, {fifteen:.2f} on {os.cpu_count()} cores"


def pin_one_core() -> None:
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})


def dist_version(dist: str) -> str | None:
    """Installed version of distribution ``dist``, or None."""
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def run_worker(script: Path, args: list[str], src: Path) -> dict:
    """Run ``script --worker OUT *args`` with ``src`` first on the path; its JSON result."""
    env = dict(os.environ, PYTHONPATH=str(src))
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "out.json"
        subprocess.run(
            [sys.executable, str(script), "--worker", str(out), *args],
            env=env,
            check=True,
            cwd=ROOT,
        )
        return json.loads(out.read_text())


def alternate(
    script: Path, args: list[str], trees: dict[str, Path], repeats: int
) -> dict[str, list[dict]]:
    """``repeats`` rounds over ``trees`` (name -> src folder), ABBA order; results per name."""
    names = list(trees)
    out: dict[str, list[dict]] = {n: [] for n in names}
    for r in range(repeats):
        for name in names if r % 2 == 0 else names[::-1]:
            print(f"  round {r + 1}/{repeats}: {name} ({trees[name]})", file=sys.stderr, flush=True)
            out[name].append(run_worker(script, args, trees[name]))
    return out
