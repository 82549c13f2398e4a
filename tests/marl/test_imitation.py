"""Imitation before reinforcement (marl.imitation) on the slot game: the clone plays as its
teacher, it is the initial policy the run validates first and the KL penalty refers to, and a
resumed run restores it."""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass

import numpy as np
import pytest
import torch
from slot_env import SlotEnv, SlotSpec, all_go, by_weight

from safe_rmm.marl.config import TrainConfig
from safe_rmm.marl.generic import train
from safe_rmm.marl.imitation import fit
from safe_rmm.marl.networks import Actor
from safe_rmm.marl.run_seeds import validation_seeds

VALIDATION_EPISODES = 32


@dataclass(frozen=True)
class Scripted:
    """A slot-game policy (observations -> actions) as a teacher factory."""

    fn: object

    def __call__(self, env):
        return self

    def reset(self, seed: int) -> None:
        pass

    def act(self, obs: dict) -> dict:
        return self.fn(obs)


def _run(out, teacher, **overrides):
    """A run that imitates ``teacher`` and then does not move (lr 0): (run, validated shares of
    the optimum)."""
    settings = dict(
        episodes=4,
        episodes_per_update=2,
        workers=1,
        validate_every=4,
        validate_episodes=VALIDATION_EPISODES,
        checkpoint_every=2,
        lr_actor=0.0,
        imitate="scripted",
        imitate_episodes=64,
    )
    cfg = TrainConfig(**{**settings, **overrides})
    run = train(SlotSpec(3), cfg, out, 0, teacher_fn=Scripted(teacher))
    env = SlotEnv(3)
    optimum = []
    for s in validation_seeds(0, VALIDATION_EPISODES):
        env.reset(seed=s)
        optimum.append(env.optimum())
    with open(out / "validation.csv") as fh:
        rows = list(csv.DictReader(fh))
    return run, [float(r["efficiency_return"]) / np.mean(optimum) for r in rows]


def test_the_clone_of_the_optimal_teacher_plays_as_it(tmp_path):
    run, shares = _run(tmp_path, by_weight)
    record = json.loads((tmp_path / "imitation.json").read_text())
    assert record["imitation_accuracy"] > 0.98 and record["episodes"] == 64
    assert min(record["imitation_recall"].values()) > 0.9, record["imitation_recall"]
    assert shares[0] >= 0.98  # validated before the first update: the clone itself
    learner = run.learner
    for k, v in learner.actor.state_dict().items():  # lr 0: still the clone, which is pi_0
        torch.testing.assert_close(v, learner.actor_init.state_dict()[k])


def test_the_clone_of_the_greedy_trap_plays_the_trap(tmp_path):
    """The negative control: the same imitation of a bad teacher scores as badly."""
    _, shares = _run(tmp_path, all_go)
    assert shares[0] < 0.0


def test_a_resumed_run_restores_the_clone(tmp_path):
    run, _ = _run(tmp_path, by_weight, lr_actor=5e-4, episodes=4)
    cfg = run.cfg.model_copy(update={"episodes": 6})
    again = train(SlotSpec(3), cfg, tmp_path / "again", 0, teacher_fn=Scripted(by_weight))
    resumed = type(run)(
        cfg,
        SlotSpec(3),
        tmp_path,
        0,
        (run.learner.obs_dim, SlotEnv(3).state().shape[0], run.learner.n_actions),
        np.zeros(run.learner.obs_dim, np.float32),
        run.fingerprint,
        {},
        teacher_fn=Scripted(all_go),  # not played again: the clone comes from the checkpoint
    )
    assert resumed.restore()
    for k, v in again.learner.actor_init.state_dict().items():
        torch.testing.assert_close(v, resumed.learner.actor_init.state_dict()[k])


def test_without_a_teacher_nothing_is_imitated(tmp_path):
    cfg = TrainConfig(episodes=2, episodes_per_update=2, workers=1, validate_every=0)
    run = train(SlotSpec(3), cfg, tmp_path, 0)
    assert not (tmp_path / "imitation.json").exists()
    assert "actor_init" not in run.learner.modules()
    with pytest.raises(ValueError, match="imitate"):
        train(SlotSpec(3), cfg.model_copy(update={"imitate": "x"}), tmp_path / "b", 0)


@dataclass
class _Rows:
    """A teacher's episode as :func:`fit` reads it: one trajectory, its stats."""

    obs: np.ndarray
    mask: np.ndarray
    act: np.ndarray

    @property
    def trajectories(self):
        return [self]

    stats = {"efficiency_return": 0.0}


def test_a_clone_that_never_makes_the_teachers_rare_choice_shows_in_its_recall():
    # the teacher takes action 1 exactly when feature 0 is positive, 2 % of the rows
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(2000, 4)).astype(np.float32)
    obs[:, 0] = np.where(np.arange(2000) % 50 == 0, 1.0, -1.0)
    rows = _Rows(obs, np.ones((2000, 3), np.float32), (obs[:, 0] > 0).astype(np.int64))
    torch.manual_seed(0)
    few = fit(Actor(4, 3, 16, first_bias=1.5), [rows], epochs=5)
    assert few["imitation_accuracy"] == pytest.approx(0.98)  # the majority alone
    assert few["imitation_recall"] == {"0": 1.0, "1": 0.0}
    torch.manual_seed(0)
    enough = fit(Actor(4, 3, 16, first_bias=1.5), [rows], epochs=2000)
    assert enough["imitation_recall"]["1"] == 1.0
