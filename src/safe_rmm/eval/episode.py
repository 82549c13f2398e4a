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
        collisions: (i, j, time, relative speed) of each onset counted in ``collision_events``.
        hdv_collision_events, hdv_collisions: the same for onsets between two HDVs (e.g. two
            red-light runners), which the CAV counts leave out by definition.
        spawn_barrier: the smallest true barrier of the spawned state (NaN when not measured):
            negative means the episode started outside the robust controller's safe set.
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
    hdv_collision_events: int = 0
    hdv_collisions: list = field(default_factory=list)
    spawn_barrier: float = float("nan")

    @property
    def spawn_safe(self) -> bool:
        """False only when the spawn was measured outside the safe set (``spawn_barrier`` < 0)."""
        return not self.spawn_barrier < 0.0

    def to_dict(self) -> dict:
        return asdict(self)


def run_episode(
    env,
    policy,
    seed: int,
    barrier_probe=None,
    frames: list | None = None,
    spawn_probe=None,
    trace: bool = False,
) -> EpisodeRecord:
    """Play one episode of ``env`` with ``policy`` from ``seed``.

    Args:
        barrier_probe: optional callable ``(env) -> float`` giving the smallest true barrier
            value of the current state; its minimum over the episode is recorded.
        frames: when a list, ``env.render()`` frames are appended to it.
        spawn_probe: optional callable ``(env) -> float``, the smallest true barrier of the
            spawned state (``spawn_barrier``).
        trace: record every physics substep (``env.world.trace``, for
            :mod:`safe_rmm.eval.export`); the episode is the same.

    Raises:
        SpawnError: the scenario could not spawn this seed (:func:`play_or_skip` records it).
    """
    obs, _ = env.reset(seed=seed)
    fused = env.fused
    if trace:  # the fused fast path has no per-substep hook; the generic one is bit-identical
        env.world.start_trace()
        env.fused = False
    try:
        return _play(env, policy, seed, obs, barrier_probe, frames, spawn_probe)
    finally:
        env.fused = fused


def _play(env, policy, seed, obs, barrier_probe, frames, spawn_probe) -> EpisodeRecord:
    spawn_barrier = float(spawn_probe(env)) if spawn_probe is not None else float("nan")
    policy.reset(seed)
    gamma = env.cfg.env.gamma
    tot = dict.fromkeys(env.possible_agents, 0.0)
    disc, steps = 1.0, 0
    summary: dict = {}
    min_b = float("inf")
    if frames is not None:
        frames.append(env.render())
    while env.agents:
        obs, rewards, _, _, infos = env.step(policy.act(obs))
        for agent, info in infos.items():
            tot[agent] += disc * rewards[agent]
            summary = info.get("episode", summary)  # on the last step (safe_rmm.env.summary)
        disc *= gamma
        steps += 1
        if barrier_probe is not None:
            min_b = min(min_b, barrier_probe(env))
        if frames is not None:
            frames.append(env.render())
    world = env.world
    cav = set(world.cav_idx.tolist())
    events = [c for c in world.collisions if c.i in cav or c.j in cav]
    hdv_events = [c for c in world.collisions if c.i not in cav and c.j not in cav]
    return EpisodeRecord(
        seed=int(seed),
        collision_events=summary["collisions"],
        collided=summary["collided"],
        efficiency_return=summary["efficiency_return"],
        total_return=float(np.mean(list(tot.values()))),
        success=summary["success"],
        fallback_rate=summary["fallback_rate"],
        min_true_barrier=min_b if barrier_probe is not None else float("nan"),
        steps=steps,
        sim_time=float(world.time),
        collisions=_rows(events),
        hdv_collision_events=len(hdv_events),
        hdv_collisions=_rows(hdv_events),
        spawn_barrier=spawn_barrier,
    )


def _rows(events: list) -> list:
    return [(c.i, c.j, round(c.time, 3), round(c.rel_speed, 3)) for c in events]


@dataclass(frozen=True)
class SpawnFailure:
    """An episode seed that the scenario could not spawn (kept out of every count)."""

    seed: int
    error: str


def play_or_skip(env, policy, seed: int, **kwargs) -> EpisodeRecord | SpawnFailure:
    """:func:`run_episode`, or a :class:`SpawnFailure` when the seed cannot be spawned, so that
    one such seed does not abort a whole evaluation cell."""
    from safe_rmm.scenarios.base import SpawnError

    try:
        return run_episode(env, policy, seed, **kwargs)
    except SpawnError as exc:
        return SpawnFailure(int(seed), str(exc))
