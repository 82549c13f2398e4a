"""Per-update diagnostics of the learner: does the critic explain the returns, is there a signal
in the advantages, how far did the policy move.

* ``explained_variance``: ``1 - Var(R - V) / Var(R)`` of the returns R against the values V the
  advantages were computed with (1: perfect, 0: no better than a constant, < 0: worse);
  ``explained_variance_after``: the same with the critic after the update (in-sample fit).
* ``adv_snr_k``: for each action k taken at least twice in the batch, how far the mean GAE
  advantage of the rows that took it lies from the batch's mean advantage (the loss normalises
  the advantages, so only this difference moves the policy), in standard errors:
  ``(mean_k - mean) / (std_k / sqrt(n_k))``, a t-statistic: within ``+-1`` when the batch
  cannot tell action k from the average action, beyond ``+-2`` when it can. ``adv_mean_k`` is
  the raw mean of action k, ``adv_mean`` the batch's (its offset from 0 is the critic's bias,
  in units of the return), ``act_share_k`` the share of the batch's rows that took k.
* ``kl_final``: the approximate KL(old || new) ``E[(r - 1) - log r]`` over the whole batch after
  the update's last epoch (the trainer's ``approx_kl`` is the mean over minibatches during
  it); ``clip_frac``: the share of rows whose ratio r left ``[1 - clip, 1 + clip]``.
* ``kl_to_init``: the mean KL(pi || pi_0) [nats] of the policy after the update against the
  initial one, over the batch's observations; ``greedy_as_init``: the share of the batch's rows
  at which both choose the same greedy action (1 while the greedy policy has not drifted).
"""

from __future__ import annotations

import numpy as np
import torch

from safe_rmm.marl import losses


def explained_variance(ret: torch.Tensor, values: torch.Tensor) -> float:
    """``1 - Var(ret - values) / Var(ret)`` over (B,) tensors; NaN when the returns are constant."""
    var = float(ret.double().var()) if len(ret) > 1 else 0.0
    if var <= 0:
        return float("nan")
    return 1.0 - float((ret.double() - values.double()).var()) / var


def advantage_by_action(adv: torch.Tensor, act: torch.Tensor, n_actions: int) -> dict:
    """``adv_mean``, ``adv_snr_k``, ``adv_mean_k`` and ``act_share_k`` (module docstring) of
    (B,) tensors; the SNR and mean of an action only where it was taken at least twice."""
    adv = adv.double()
    centre = float(adv.mean())
    out = {"adv_mean": centre}
    for k in range(n_actions):
        a = adv[act == k]
        out[f"act_share_{k}"] = len(a) / max(len(adv), 1)
        if len(a) < 2:
            continue
        mean, std = float(a.mean()), float(a.std())
        out[f"adv_mean_{k}"] = mean
        out[f"adv_snr_{k}"] = (mean - centre) / (std / np.sqrt(len(a))) if std > 0 else float("nan")
    return out


def policy_shift(
    actor,
    obs: torch.Tensor,
    mask: torch.Tensor,
    act: torch.Tensor,
    logp_old: torch.Tensor,
    clip: float,
) -> dict:
    """``kl_final`` and ``clip_frac`` of the actor now against the behaviour log-probabilities
    ``logp_old`` (B,) of the actions ``act`` (B,) taken at ``obs`` (B, F) with ``mask`` (B, A)."""
    with torch.no_grad():
        log_ratio = actor.dist(obs, mask).log_prob(act) - logp_old
        kl = float((torch.expm1(log_ratio) - log_ratio).mean())
        clipped = float(((log_ratio.exp() - 1).abs() > clip).float().mean())
    return {"kl_final": kl, "clip_frac": clipped}


def distance_to(actor, initial, obs: torch.Tensor, mask: torch.Tensor) -> dict:
    """``kl_to_init`` and ``greedy_as_init`` (module docstring) of ``actor`` against ``initial``
    at ``obs`` (B, F) with ``mask`` (B, A)."""
    with torch.no_grad():
        kl = float(losses.kl_to(actor, initial, obs, mask).mean())
        same = actor.logits(obs, mask).argmax(-1) == initial.logits(obs, mask).argmax(-1)
    return {"kl_to_init": kl, "greedy_as_init": float(same.float().mean())}
