"""Validation during training (marl/run.py): the best policy kept and loaded, and a validation
value that evaluation reproduces."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from safe_rmm.eval.envspec import EnvSpec
from safe_rmm.eval.episode import run_episode
from safe_rmm.eval.training import load_run, method_config, train
from safe_rmm.marl.run_seeds import validation_seeds


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("val") / "run"
    cfg = method_config(
        "safe_mm",
        "highway",
        None,
        [
            "scenario.episode_time=3",
            "train.episodes=8",
            "train.workers=1",
            "train.epochs=1",
            "train.checkpoint_every=4",
            "train.validate_every=2",
            "train.validate_episodes=3",
            "train.lr_actor=0.05",
        ],
    )
    train("safe_mm", cfg, 5, out, progress=False)
    return out, cfg


def test_the_best_validation_is_kept_and_loaded(run):
    out, _ = run
    rows = list(csv.DictReader(open(out / "validation.csv")))
    assert [int(r["episode"]) for r in rows] == [0, 2, 4, 6, 8]
    eff = [float(r["efficiency_return"]) for r in rows]
    first_best = int(np.argmax(eff))  # argmax: the first of equal maxima
    assert [r["best"] == "True" for r in rows][first_best]
    _, _, best = load_run(out)
    _, _, last = load_run(out, "last")
    assert best.checkpoint == f"best@{rows[first_best]['episode']}"
    assert last.checkpoint == "last@8"


def test_evaluation_reproduces_the_best_validation_value(run):
    """The greedy policy evaluated on the validation seeds gives the recorded value: the
    validation plays exactly what evaluation plays."""
    out, cfg = run
    rows = list(csv.DictReader(open(out / "validation.csv")))
    best = max(float(r["efficiency_return"]) for r in rows)
    _, _, policy = load_run(out)
    env = EnvSpec(cfg, "none", "robust_mpc")()
    got = [run_episode(env, policy, s).efficiency_return for s in validation_seeds(5, 3)]
    assert np.mean(got) == pytest.approx(best, abs=1e-9)


def test_a_run_that_never_improves_keeps_the_initial_policy(tmp_path):
    """The initial policy is validated before the first update; with a negligible learning rate
    every validation ties with it and the earliest, episode 0, is kept."""
    cfg = method_config(
        "safe_mm",
        "highway",
        None,
        [
            "scenario.episode_time=3",
            "train.episodes=4",
            "train.workers=1",
            "train.epochs=1",
            "train.checkpoint_every=4",
            "train.validate_every=2",
            "train.validate_episodes=2",
            "train.lr_actor=1e-12",
        ],
    )
    out = tmp_path / "run"
    train("safe_mm", cfg, 2, out, progress=False)
    rows = list(csv.DictReader(open(out / "validation.csv")))
    assert [int(r["episode"]) for r in rows] == [0, 2, 4]
    assert len({r["efficiency_return"] for r in rows}) == 1
    assert [r["best"] for r in rows] == ["True", "False", "False"]
    assert load_run(out)[2].checkpoint == "best@0"
