"""Loss terms of (robust) MAPPO (paper Eq. loss_func, SPEC 5).

* clipped surrogate on the advantage, or on ``A_hat + kappa * Q_(o, a)`` with both normalised to
  zero mean / unit variance per minibatch (a common scale);
* the state regulariser: ``max_{o' in B_eps(o)} KL(pi(.|o) || pi(.|o'))`` by a few signed-gradient
  steps inside the box (SA-PPO style), weighted by state importance (spread of Q_ over actions);
* the penalty ``KL(pi || pi_0)`` towards the initial policy (:func:`kl_to`);
* the worst-case TD target ``y = r + gamma (1 - d) min_{a' in A_eps(o')} Q_target(o', a')``;
* the Huber value loss on normalised returns.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from safe_rmm.marl.bounds import reachable_actions


def normalise(x: torch.Tensor) -> torch.Tensor:
    """Zero mean, unit variance (a single element is only centred)."""
    x = x - x.mean()
    return x / (x.std() + 1e-8) if len(x) > 1 else x


def clipped_surrogate(
    logp: torch.Tensor, logp_old: torch.Tensor, adv: torch.Tensor, clip: float
) -> torch.Tensor:
    """PPO's clipped objective, as a loss (to minimise)."""
    ratio = torch.exp(logp - logp_old)
    return -torch.min(ratio * adv, ratio.clamp(1 - clip, 1 + clip) * adv).mean()


def robust_advantage(adv: torch.Tensor, q_sa: torch.Tensor | None, kappa: float) -> torch.Tensor:
    """``normalise(A) + kappa * normalise(Q_(o, a))``; exactly ``normalise(A)`` when kappa = 0."""
    adv = normalise(adv)
    if kappa == 0 or q_sa is None:
        return adv
    return adv + kappa * normalise(q_sa.detach())


def policy_loss(
    actor, obs, mask, act, logp_old, adv, clip: float, entropy: float
) -> tuple[torch.Tensor, dict]:
    """Clipped surrogate minus the entropy bonus, and diagnostics (``approx_kl``: the
    non-negative estimator ``E[(r - 1) - log r]`` of KL(old || new), ``r`` the ratio)."""
    dist = actor.dist(obs, mask)
    logp = dist.log_prob(act)
    ent = dist.entropy().mean()
    loss = clipped_surrogate(logp, logp_old, adv, clip) - entropy * ent
    log_ratio = (logp - logp_old).detach()
    approx_kl = (torch.expm1(log_ratio) - log_ratio).mean()
    return loss, {"entropy": float(ent.detach()), "approx_kl": float(approx_kl)}


def _kl(p_ref: torch.Tensor, logp_ref: torch.Tensor, logits: torch.Tensor) -> torch.Tensor:
    return (p_ref * (logp_ref - F.log_softmax(logits, dim=-1))).sum(-1)


def kl_to(actor, reference, obs: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Per-sample KL(pi(.|o) || pi_ref(.|o)) (B,) [nats] of ``actor`` against ``reference``
    (detached) at ``obs`` (B, F) over the actions ``mask`` (B, A) allows."""
    logits = actor.logits(obs, mask)
    with torch.no_grad():
        logp_ref = F.log_softmax(reference.logits(obs, mask), dim=-1)
    logp = F.log_softmax(logits, dim=-1)
    return (logp.exp() * (logp - logp_ref)).sum(-1)


def state_kl(
    actor,
    obs: torch.Tensor,
    mask: torch.Tensor,
    half: torch.Tensor,
    steps: int,
    gen: torch.Generator,
) -> torch.Tensor:
    """Per-sample KL(pi(.|o) || pi(.|o + delta)) at an approximate worst delta in the box.

    Args:
        half: (F,) box half-widths (zero on the ego features).
        steps: signed-gradient ascent steps of size ``2 * half / steps``.
    """
    with torch.no_grad():
        logp_ref = F.log_softmax(actor.logits(obs, mask), dim=-1)
        p_ref = logp_ref.exp()
    delta = (torch.rand(obs.shape, generator=gen) * 2 - 1) * half
    for _ in range(steps):
        delta.requires_grad_(True)
        kl = _kl(p_ref, logp_ref, actor.logits(obs + delta, mask)).sum()
        (grad,) = torch.autograd.grad(kl, delta)
        delta = torch.max(torch.min(delta.detach() + 2 * half / steps * grad.sign(), half), -half)
    logp_now = F.log_softmax(actor.logits(obs, mask), dim=-1)
    return _kl(logp_now.exp(), logp_now, actor.logits(obs + delta, mask))


def importance(q_values: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """State importance: spread of Q_ over the allowed actions, scaled to mean 1 (detached)."""
    q = q_values.detach()
    allowed = mask > 0
    hi = torch.where(allowed, q, torch.full_like(q, -torch.inf)).max(1).values
    lo = torch.where(allowed, q, torch.full_like(q, torch.inf)).min(1).values
    spread = (hi - lo).clamp(min=0)
    return spread / (spread.mean() + 1e-8)


def worst_case_target(
    q_target,
    actor,
    next_obs,
    next_mask,
    rew,
    done,
    gamma: float,
    eps: float,
    scale: torch.Tensor,
    mode: str,
) -> torch.Tensor:
    """TD target of the worst-case Q: min over the IBP-reachable (or all allowed) actions."""
    with torch.no_grad():
        q_next = q_target(next_obs)
        if mode == "ibp":
            reach = reachable_actions(actor, next_obs, next_mask, eps, scale)
        else:
            reach = next_mask > 0
        q_min = torch.where(reach, q_next, torch.full_like(q_next, torch.inf)).min(1).values
        q_min = torch.where(torch.isfinite(q_min), q_min, torch.zeros_like(q_min))
        return rew + gamma * (1 - done) * q_min


def value_loss(pred: torch.Tensor, target: torch.Tensor, delta: float) -> torch.Tensor:
    """Huber loss between normalised value predictions and normalised returns."""
    return F.huber_loss(pred, target, delta=delta)
