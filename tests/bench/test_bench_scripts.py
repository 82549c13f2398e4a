"""Every ``bench/`` script runs end to end with its smallest budget (a smoke test, never timed).

Each script runs as a user runs it (``python bench/NAME.py``, a fresh process whose
``sys.path[0]`` is ``bench/``), so a script that shadows a package (``bench/sumo.py`` once
imported itself instead of the ``sumo`` package) or fails to print its table cannot land.
A new script must be given its smallest budget in ``SMOKE``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
BENCH = ROOT / "bench"
LIBRARIES = {"ab.py"}  # helpers imported by the scripts, not scripts

# script -> (arguments of its smallest budget, a line its printed table must contain);
# "{tmp}" in an argument stands for the test's temporary folder
SMOKE: dict[str, tuple[list[str], str]] = {
    "sim.py": (["--seconds", "0.2", "--episode-time", "1"], "ratio intersection"),
    "sumo_backend.py": (
        ["--seconds", "0.2", "--episode-time", "1"],
        "ratio intersection/robust_mpc",
    ),
    "closed_loop.py": (
        ["--episodes", "1", "--episode-time", "1", "--peer-seconds", "0.2"],
        "intersection-v0",
    ),
    "controller.py": (
        ["--episodes", "1", "--episode-time", "1", "--nlp-ticks", "20"],
        "nonlinear_mpc",
    ),
    "fallbacks.py": (["--episodes", "1", "--episode-time", "2"], "fallback rate"),
    "scaling.py": (["--cavs", "1", "8", "--episodes", "1", "--episode-time", "1"], "CAVs"),
    "train.py": (
        [
            "--episodes",
            "4",
            "--workers",
            "1",
            "--methods",
            "safe_rmm",
            "--scenarios",
            "intersection",
            "--validate-episodes",
            "1",
            "--episode-time",
            "2",
        ],
        "200 ep [s]",
    ),
    "demand.py": (
        ["--episodes", "2", "--episode-time", "1", "--setting", "n_cavs=6"],
        "best_of",
    ),
    "oracle.py": (
        ["--scenario", "intersection", "--episodes", "1", "--episode-time", "2"],
        "mean exact - local",
    ),
    "headroom.py": (
        [
            "--episodes",
            "2",
            "--episode-time",
            "2",
            "--noises",
            "none",
            "--scenarios",
            "intersection",
        ],
        "order_oracle",
    ),
    "robustness.py": (
        ["--episodes", "1", "--episode-time", "1", "--epsilons", "0", "5.5", "--noises", "none"],
        "eff.ret [95% CI]",
    ),
    "ablation.py": (
        [
            "--out",
            "{tmp}/ablation",
            "--episodes",
            "2",
            "--seeds",
            "0",
            "--eval-episodes",
            "2",
            "--variant",
            "short:scenario.episode_time=2",
            "--set",
            "planner.action_set=coordinated",
            "--reference",
            "first_come",
        ],
        "- first_come",
    ),
    "sb3_reference.py": (
        ["--work", "slot", "--episodes", "16", "--seeds", "0", "--eval-episodes", "4"],
        "MAPPO - SB3",
    ),
}


def test_every_script_has_a_smoke_budget():
    scripts = {p.name for p in BENCH.glob("*.py")} - LIBRARIES
    assert scripts == set(SMOKE), "give each bench/ script its smallest budget in SMOKE"


@pytest.mark.parametrize("script", sorted(SMOKE))
def test_script_runs_and_prints_its_table(script, tmp_path):
    args, expected = SMOKE[script]
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    out = tmp_path / "result.json"
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    proc = subprocess.run(
        [sys.executable, str(BENCH / script), *args, "--json", str(out)],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert expected in proc.stdout, proc.stdout[-2000:]
    assert json.loads(out.read_text())  # a non-empty JSON result
