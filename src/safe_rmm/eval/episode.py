"""Run one seeded closed-loop episode and summarise it as an :class:`EpisodeRecord`."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np


@dataclass
class EpisodeRecord:
    """Outcome of one episode (means are over the CAVs).

    Attributes:
        seed: episode seed.
        collision_events: collision onsets involving at least one CAV.
        collided: True when any CAV collided.
        efficiency_return: mean over CAVs of the discounted sum of velocity + destination terms.
        total_return: mean over CAVs of the discounted sum of all reward terms.
        success: share of CAVs that reached their destination without collision.
        fallback_rate: share of CAV control decisions that ended in the controller's fallback.
        min_true_barrier: smallest true barrier value seen (NaN when not measured).
        steps: decision steps; sim_time: simulated seconds.
    """

    seed: int
    collision_events: int
    collided: bool
    efficiency_return: float
    total_return: float
    success: float
    fallback_rate: float
    min_true_barrier: float = float("nan")
    steps: int = 0
    sim_time: float = 0.0
    collisions: list = field(default_factory=list)

    def to_dict(self) -> dict:
        return asdict(self)


def run_episode(env, policy, seed: int, barrier_probe=None, frames: list | None = None
                ) -> EpisodeRecord:
    """Play one episode of ``env`` with ``policy`` from ``seed``.

    Args:
        barrier_probe: optional callable ``(env) -> float`` giving the smallest true barrier
            value of the current state; its minimum over the episode is recorded.
        frames: when a list, ``env.render()`` frames are appended to it.
    """
    obs, _ = env.reset(seed=seed)
    policy.reset(seed)
    gamma = env.cfg.env.gamma
    agents = env.possible_agents
    eff = dict.fromkeys(agents, 0.0)
    tot = dict.fromkeys(agents, 0.0)
    disc, steps, fallbacks, decisions = 1.0, 0, 0, 0
    min_b = float("inf")
    if frames is not None:
        frames.append(env.render())
    while env.agents:
        obs, rewards, _, _, infos = env.step(policy.act(obs))
        for agent, info in infos.items():
            terms = info["reward_terms"]
            eff[agent] += disc * (terms["velocity"] + terms["destination"])
            tot[agent] += disc * rewards[agent]
            fallbacks += bool(info.get("controller", {}).get("fallback", False))
            decisions += 1
        disc *= gamma
        steps += 1
        if barrier_probe is not None:
            min_b = min(min_b, barrier_probe(env))
        if frames is not None:
            frames.append(env.render())
    world = env.world
    cav = set(world.cav_idx.tolist())
    events = [c for c in world.collisions if c.i in cav or c.j in cav]
    success = float(np.mean(env.arrived & ~world.crashed[world.cav_idx]))
    return EpisodeRecord(
        seed=int(seed), collision_events=len(events), collided=bool(events),
        efficiency_return=float(np.mean(list(eff.values()))),
        total_return=float(np.mean(list(tot.values()))), success=success,
        fallback_rate=fallbacks / max(decisions, 1),
        min_true_barrier=min_b if barrier_probe is not None else float("nan"),
        steps=steps, sim_time=float(world.time),
        collisions=[(c.i, c.j, round(c.time, 3), round(c.rel_speed, 3)) for c in events],
    )
