"""The episode seeds of a training run: its training, validation and imitation episodes.

They are child streams of ``SeedSequence(seed)`` (spawn keys :data:`TRAINING_STREAM`,
:data:`VALIDATION_STREAM` and :data:`IMITATION_STREAM`), while evaluation draws from the root
(:func:`~safe_rmm.eval.evaluate.episode_seeds`), so that no training or validation episode
repeats an evaluation episode, nor one of each other.
"""

from __future__ import annotations

import numpy as np

TRAINING_STREAM = 1  # spawn key of the training episodes; evaluation draws from the root
VALIDATION_STREAM = 2  # spawn key of the validation episodes
IMITATION_STREAM = 3  # spawn key of the teacher's episodes (marl.imitation)


def training_seed(seed: int, episode: int) -> int:
    """Seed of training episode ``episode`` of a run seeded ``seed``: a child stream of
    ``SeedSequence(seed)``, so that it never repeats an evaluation episode seed
    (:func:`~safe_rmm.eval.evaluate.episode_seeds` draws from the root; ``SeedSequence([seed,
    0])`` would have repeated the first of them)."""
    ss = np.random.SeedSequence(seed, spawn_key=(TRAINING_STREAM, episode))
    return int(ss.generate_state(1)[0])


def validation_seeds(seed: int, n: int) -> list[int]:
    """The ``n`` held-out episode seeds of every validation of a run seeded ``seed`` (their own
    child stream: neither training nor evaluation episodes)."""
    ss = np.random.SeedSequence(seed, spawn_key=(VALIDATION_STREAM,))
    return [int(x) for x in ss.generate_state(n)]


def imitation_seeds(seed: int, n: int) -> list[int]:
    """The ``n`` episode seeds the teacher plays for the imitation of a run seeded ``seed``
    (:mod:`~safe_rmm.marl.imitation`; their own child stream)."""
    ss = np.random.SeedSequence(seed, spawn_key=(IMITATION_STREAM,))
    return [int(x) for x in ss.generate_state(n)]
