"""Imitation before reinforcement: the actor starts as a clone of a teacher policy.

With ``train.imitate`` (a teacher, e.g. the scripted ``first_come``), the teacher plays
``imitate_episodes`` episodes of their own seed stream
(:func:`~safe_rmm.marl.run_seeds.imitation_seeds`: neither training, validation nor
evaluation episodes), and the actor is fitted to its choices: cross-entropy of the teacher's
action under the actor's masked distribution, ``imitate_epochs`` full-batch Adam steps at
:data:`LR`. The clone becomes the initial policy ``pi_0``: the reference of the KL penalty
``kl_init``, and the first policy validated, so that a run whose training never beats the
teacher's clone keeps it. A learner that starts from a scripted policy has its return to hold
and improve on, where the default start (``keep_max_bias``) is one action's bias.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from safe_rmm.marl.networks import Actor
from safe_rmm.marl.rollout import EpisodeResult, play_episode

LR = 1e-3
"""Adam learning rate of the imitation's cross-entropy steps."""


def teacher_episodes(env, teacher, actor: Actor, seeds, gamma: float) -> list[EpisodeResult]:
    """The teacher's episodes of ``env`` from ``seeds`` (its actions; ``actor`` only scores
    them)."""
    return [play_episode(env, actor, int(s), gamma, teacher=teacher) for s in seeds]


def fit(actor: Actor, results: list[EpisodeResult], epochs: int) -> dict:
    """Fit ``actor`` (in place) to the teacher's actions in ``results``; returns the final
    cross-entropy [nats], the share of rows where the actor's most likely action is the
    teacher's, that share per action the teacher chose (its recall: a teacher whose telling
    choices are rare, e.g. ``free_lane``'s lane changes at 1.5 % of its decisions, is cloned
    by a policy that never makes them at 98.5 % accuracy), the rows, and the teacher's mean
    efficiency return."""
    trajs = [t for r in results for t in r.trajectories]
    obs = torch.as_tensor(np.concatenate([t.obs for t in trajs]))
    mask = torch.as_tensor(np.concatenate([t.mask for t in trajs]))
    act = torch.as_tensor(np.concatenate([t.act for t in trajs]))
    opt = torch.optim.Adam(actor.parameters(), LR, eps=1e-5)
    for _ in range(epochs):
        loss = F.cross_entropy(actor.logits(obs, mask), act)
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        logits = actor.logits(obs, mask)
        loss = F.cross_entropy(logits, act)
        hit = logits.argmax(-1) == act
    return {
        "imitation_loss": float(loss),
        "imitation_accuracy": float(hit.float().mean()),
        "imitation_recall": {
            str(int(a)): float(hit[act == a].float().mean()) for a in torch.unique(act)
        },
        "imitation_rows": len(act),
        "teacher_efficiency_return": float(
            np.mean([r.stats["efficiency_return"] for r in results])
        ),
    }
