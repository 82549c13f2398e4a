"""Rollouts: play whole episodes with a fixed actor, behind an executor interface.

An episode is a pure function of (actor weights, episode seed): the environment is reset with
the seed and actions are sampled from a torch generator seeded with it, so the same episode
comes out whichever process (or Ray worker) plays it. ``SerialExecutor`` plays in-process;
``ProcessExecutor`` keeps one environment per worker process (spawned, one torch thread each).
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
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


def play_episode(env, actor: Actor, seed: int, gamma: float, greedy: bool = False
                 ) -> EpisodeResult:
    """Play one episode of ``env`` with ``actor``: sampled actions (training), or the most
    likely allowed one (``greedy``, validation)."""
    gen = torch.Generator().manual_seed(int(seed))
    obs, _ = env.reset(seed=int(seed))
    rec = {a: {k: [] for k in ("obs", "mask", "state", "act", "logp", "rew")}
           for a in env.possible_agents}
    last, ended = {}, {}
    eff = dict.fromkeys(env.possible_agents, 0.0)
    ret = dict.fromkeys(env.possible_agents, 0.0)
    disc, fallbacks, decisions = 1.0, 0, 0
    while env.agents:
        agents = list(env.agents)
        o = np.stack([obs[a]["observation"] for a in agents])
        m = np.stack([obs[a]["action_mask"] for a in agents])
        state = env.state()
        with torch.no_grad():
            dist = actor.dist(torch.as_tensor(o), torch.as_tensor(m))
            probs = dist.probs
            if greedy:
                act = probs.argmax(1)
            else:
                act = torch.multinomial(probs, 1, generator=gen).squeeze(1)
            logp = dist.log_prob(act)
        obs, rewards, terms, truncs, infos = env.step(
            {a: int(act[i]) for i, a in enumerate(agents)})
        nxt = env.state()
        for i, a in enumerate(agents):
            r = rec[a]
            r["obs"].append(o[i]), r["mask"].append(m[i]), r["state"].append(state)
            r["act"].append(int(act[i])), r["logp"].append(float(logp[i]))
            r["rew"].append(float(rewards[a]))
            t = infos[a]["reward_terms"]
            eff[a] += disc * (t["velocity"] + t["destination"])
            ret[a] += disc * rewards[a]
            fallbacks += bool(infos[a].get("controller", {}).get("fallback", False))
            decisions += 1
            last[a] = (obs[a]["observation"], obs[a]["action_mask"], nxt)
            ended[a] = bool(terms[a])
        disc *= gamma
    trajs = [_trajectory(rec[a], *last[a], ended[a]) for a in env.possible_agents if rec[a]["act"]]
    world = env.world
    cav = set(world.cav_idx.tolist())
    events = [c for c in world.collisions if c.i in cav or c.j in cav]
    stats = {"return": float(np.mean(list(ret.values()))),
             "efficiency_return": float(np.mean(list(eff.values()))),
             "collisions": len(events), "collided": bool(events),
             "fallback_rate": fallbacks / max(decisions, 1),
             "success": float(np.mean(env.arrived & ~world.crashed[world.cav_idx])),
             "steps": decisions}
    return EpisodeResult(int(seed), trajs, stats)


def _trajectory(r: dict, final_obs, final_mask, final_state, terminated) -> AgentTrajectory:
    return AgentTrajectory(
        np.asarray(r["obs"], np.float32), np.asarray(r["mask"], np.int8),
        np.asarray(r["state"], np.float32), np.asarray(r["act"], np.int64),
        np.asarray(r["logp"], np.float32), np.asarray(r["rew"], np.float32),
        np.asarray(final_obs, np.float32), np.asarray(final_mask, np.int8),
        np.asarray(final_state, np.float32), terminated)


# ------------------------------------------------------------------ executors
_WORKER: dict = {}


def _init_worker(env_fn, actor_shape) -> None:
    torch.set_num_threads(1)
    _WORKER["env"] = env_fn()
    _WORKER["actor"] = Actor(*actor_shape)


def _play(weights: dict, seed: int, gamma: float, greedy: bool = False) -> EpisodeResult:
    actor = _WORKER["actor"]
    actor.load_state_dict(weights)
    return play_episode(_WORKER["env"], actor, seed, gamma, greedy)


class Executor:
    """Plays a batch of episodes with given actor weights; subclasses choose where."""

    def run(self, weights: dict, seeds: list[int], gamma: float, greedy: bool = False
            ) -> list[EpisodeResult]:
        raise NotImplementedError

    def close(self) -> None:
        pass


class SerialExecutor(Executor):
    """Everything in the calling process."""

    def __init__(self, env_fn, actor_shape: tuple[int, int, int]) -> None:
        self.env, self.actor = env_fn(), Actor(*actor_shape)

    def run(self, weights, seeds, gamma, greedy=False):
        self.actor.load_state_dict(weights)
        return [play_episode(self.env, self.actor, s, gamma, greedy) for s in seeds]


class ProcessExecutor(Executor):
    """A pool of spawned processes, each holding its own environment."""

    def __init__(self, env_fn, actor_shape: tuple[int, int, int], workers: int) -> None:
        ctx = mp.get_context("spawn")
        self.pool = cf.ProcessPoolExecutor(workers, mp_context=ctx, initializer=_init_worker,
                                           initargs=(env_fn, actor_shape))

    def run(self, weights, seeds, gamma, greedy=False):
        futures = [self.pool.submit(_play, weights, s, gamma, greedy) for s in seeds]
        return [f.result() for f in futures]

    def close(self) -> None:
        self.pool.shutdown(cancel_futures=True)


def make_executor(env_fn, actor_shape, workers: int, ray_address: str | None = None
                  ) -> Executor:
    """Ray when an address is given; else serial for one worker, a process pool otherwise."""
    if ray_address:
        from safe_rmm.marl.ray_executor import RayExecutor

        return RayExecutor(env_fn, actor_shape, workers, ray_address)
    if workers <= 1:
        return SerialExecutor(env_fn, actor_shape)
    return ProcessExecutor(env_fn, actor_shape, workers)
