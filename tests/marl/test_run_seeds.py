"""The episode seeds of a training run (marl/run_seeds.py): training and validation episodes
never repeat evaluation episodes, nor each other."""

from __future__ import annotations

from safe_rmm.eval.evaluate import episode_seeds
from safe_rmm.marl.run_seeds import training_seed, validation_seeds


def test_training_episodes_never_repeat_evaluation_episodes():
    """Before the spawn key, ``training_seed(0, 0)`` was ``episode_seeds(0, 1)[0]``."""
    evaluation = {s for seed in range(5) for s in episode_seeds(seed, 200)}
    training = [training_seed(seed, e) for seed in range(5) for e in range(400)]
    assert not evaluation & set(training)
    assert len(set(training)) == len(training)
    assert training_seed(3, 7) == training_seed(3, 7)


def test_validation_episodes_are_held_out():
    val = {s for seed in range(5) for s in validation_seeds(seed, 50)}
    evaluation = {s for seed in range(5) for s in episode_seeds(seed, 200)}
    training = {training_seed(seed, e) for seed in range(5) for e in range(400)}
    assert len(val) == 250 and not val & evaluation and not val & training
    assert validation_seeds(3, 4) == validation_seeds(3, 10)[:4]
