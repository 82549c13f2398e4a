"""Rollouts: play whole episodes with a fixed actor.

An episode is a pure function of (actor weights, episode seed): the environment is reset with
the seed and actions are sampled from a torch generator seeded with it, so the same episode
comes out whichever process (or Ray worker) plays it. Where episodes are played (in-process,
spawned processes, Ray) is :mod:`safe_rmm.marl.executors`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from safe_rmm.marl.networks import Actor


@dataclass
class AgentTrajectory:
    """One agent's steps in one episode (T steps).

    obs (T, F), mask (T, A), state (T, S), act (T,), logp (T,), rew (T,), final_obs (F,),
    final_mask (A,), final_state (S,), terminated: whether the last step ended the agent
    (no bootstrap) rather than a time-out.
    """

    obs: np.ndarray
    mask: np.ndarray
    state: np.ndarray
    act: np.ndarray
    logp: np.ndarray
    rew: np.ndarray
    final_obs: np.ndarray
    final_mask: np.ndarray
    final_state: np.ndarray
    terminated: bool


@dataclass
class EpisodeResult:
    """Trajectories of every agent and the episode's summary statistics."""

    seed: int
    trajectories: list[AgentTrajectory]
    stats: dict = field(default_factory=dict)


def play_episode(
    env, actor: Actor, seed: int, gamma: float, greedy: bool = False, teacher=None
) -> EpisodeResult:
    """Play one episode of ``env`` with ``actor``: sampled actions (training), or the most
    likely allowed one (``greedy``, validation); with a ``teacher`` (a policy: ``reset(seed)``,
    ``act(obs) -> {agent: action}``), the teacher's actions, and ``logp`` the actor's of them
    (:mod:`~safe_rmm.marl.imitation`).

    ``env`` is any PettingZoo ParallelEnv with observations ``{"observation", "action_mask"}``
    and a global ``state()``. The episode's summary (validation reads its
    ``efficiency_return`` and ``collisions``) is the one the env puts in its last infos under
    ``"episode"`` (as Gymnasium's ``RecordEpisodeStatistics``;
    :mod:`safe_rmm.env.summary`); an env without one gets the return as its efficiency return,
    no fallbacks, and ``env.episode_stats()`` where defined.
    """
    gen = torch.Generator().manual_seed(int(seed))
    obs, _ = env.reset(seed=int(seed))
    if teacher is not None:
        teacher.reset(int(seed))
    rec: dict[str, dict[str, list]] = {
        a: {k: [] for k in ("obs", "mask", "state", "act", "logp", "rew")}
        for a in env.possible_agents
    }
    last, ended, summary = {}, {}, None
    ret = dict.fromkeys(env.possible_agents, 0.0)
    disc, decisions = 1.0, 0
    while env.agents:
        agents = list(env.agents)
        o = np.stack([obs[a]["observation"] for a in agents])
        m = np.stack([obs[a]["action_mask"] for a in agents])
        state = env.state()
        with torch.no_grad():
            dist = actor.dist(torch.as_tensor(o), torch.as_tensor(m))
            probs = dist.probs
            if teacher is not None:
                chosen = teacher.act(obs)
                act = torch.as_tensor([int(chosen[a]) for a in agents])
            elif greedy:
                act = probs.argmax(1)
            else:
                act = torch.multinomial(probs, 1, generator=gen).squeeze(1)
            logp = dist.log_prob(act)
        obs, rewards, terms, truncs, infos = env.step(
            {a: int(act[i]) for i, a in enumerate(agents)}
        )
        nxt = env.state()
        for i, a in enumerate(agents):
            r = rec[a]
            r["obs"].append(o[i])
            r["mask"].append(m[i])
            r["state"].append(state)
            r["act"].append(int(act[i]))
            r["logp"].append(float(logp[i]))
            r["rew"].append(float(rewards[a]))
            ret[a] += disc * rewards[a]
            summary = infos[a].get("episode", summary)
            decisions += 1
            last[a] = (obs[a]["observation"], obs[a]["action_mask"], nxt)
            ended[a] = bool(terms[a])
        disc *= gamma
    trajs = [_trajectory(rec[a], *last[a], ended[a]) for a in env.possible_agents if rec[a]["act"]]
    mean_return = float(np.mean(list(ret.values())))
    if summary is None:
        counts: dict = getattr(env, "episode_stats", dict)()
        summary = {"efficiency_return": mean_return, **counts, "fallback_rate": 0.0}
    stats = {"return": mean_return, **summary, "steps": decisions}
    return EpisodeResult(int(seed), trajs, stats)


def _trajectory(r: dict, final_obs, final_mask, final_state, terminated) -> AgentTrajectory:
    return AgentTrajectory(
        np.asarray(r["obs"], np.float32),
        np.asarray(r["mask"], np.int8),
        np.asarray(r["state"], np.float32),
        np.asarray(r["act"], np.int64),
        np.asarray(r["logp"], np.float32),
        np.asarray(r["rew"], np.float32),
        np.asarray(final_obs, np.float32),
        np.asarray(final_mask, np.int8),
        np.asarray(final_state, np.float32),
        terminated,
    )
