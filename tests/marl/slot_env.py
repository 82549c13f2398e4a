"""A tiny synthetic PettingZoo ParallelEnv for learning checks: who goes first through a slot.

No driving code. ``n`` agents (2 to 4) wait at a slot that passes one agent per step. Agent i
carries a weight w_i (a shuffled level of ``linspace(0.25, 1, n)`` plus a jitter of at most
``jitter``; observed by every agent). Each step, every agent still waiting chooses GO (action
0) or WAIT (action 1); an agent that has passed may only WAIT (its action mask). The team
reward, the same for every agent, is

    r_t = sum of w_i * decay**t over the agents that pass at step t   (exactly one GO passes)
          - collision_cost                                            (two or more GO: nobody)

The episode ends (every agent terminates) once all have passed or after ``n + 1`` steps.

* The optimum (:meth:`SlotEnv.optimum`, by brute force over the orders) lets the agents pass
  one per step in decreasing weight: :func:`by_weight` plays it from the observations alone.
* The greedy trap: GO is every agent's best action if the others wait, and the learner's
  initial policy prefers action 0 (``train.keep_max_bias``), but when everyone takes it the
  team pays ``collision_cost`` every step (:func:`all_go`, a negative return).
* The order trap: taking turns by index (:func:`by_index`) is collision-free but ignores the
  weights; it scores about 80 % of the optimum (n = 3), below a 95 % learning check.

Observation of agent i (F = 2n + 1): its own (w_i, passed_i), the others' (w_j, passed_j) for
j = i+1, ..., i+n-1 (mod n), and t / (n + 1). Global state (S = 2n + 1): all weights, all
passed flags, t / (n + 1).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

GO, WAIT = 0, 1


class SlotEnv(ParallelEnv):
    """The slot game (module docstring); ``gamma`` discounts :meth:`optimum` like the trainer."""

    metadata = {"name": "slot_v0", "render_modes": []}

    def __init__(
        self,
        n: int = 3,
        decay: float = 0.5,
        collision_cost: float = 0.5,
        jitter: float = 0.1,
        gamma: float = 0.99,
    ) -> None:
        if not 2 <= n <= 4:
            raise ValueError(f"n must be 2..4, got {n}")
        self.n, self.decay, self.cost, self.jitter, self.gamma = (
            n,
            decay,
            collision_cost,
            jitter,
            gamma,
        )
        self.horizon = n + 1
        self._orders = (np.arange(n)[:, None] + np.arange(n)[None]) % n  # (n, n): i, i+1, ...
        self.possible_agents = [f"agent_{i}" for i in range(n)]
        self.agents: list[str] = []
        dim = 2 * n + 1
        self._obs_space = spaces.Dict(
            {
                "observation": spaces.Box(-np.inf, np.inf, (dim,), np.float32),
                "action_mask": spaces.Box(0, 1, (2,), np.int8),
            }
        )
        self._act_space = spaces.Discrete(2)
        self.state_space = spaces.Box(-np.inf, np.inf, (dim,), np.float32)
        self.n_actions = 2
        self.w = np.zeros(n)
        self.passed = np.zeros(n, dtype=bool)
        self.t, self.score, self.collisions = 0, 0.0, 0

    def observation_space(self, agent: str) -> spaces.Space:
        return self._obs_space

    def action_space(self, agent: str) -> spaces.Space:
        return self._act_space

    def reset(self, seed: int | None = None, options: dict | None = None):
        rng = np.random.default_rng(seed)
        levels = np.linspace(0.25, 1.0, self.n)
        self.w = rng.permutation(levels) + rng.uniform(-self.jitter, self.jitter, self.n)
        self.passed[:] = False
        self.t, self.score, self.collisions = 0, 0.0, 0
        self.agents = list(self.possible_agents)
        return self._observe(), {a: {} for a in self.agents}

    def step(self, actions: dict):
        go = [
            i
            for i, a in enumerate(self.possible_agents)
            if not self.passed[i] and int(actions[a]) == GO
        ]
        if len(go) == 1:
            reward = float(self.w[go[0]] * self.decay**self.t)
            self.passed[go[0]] = True
        else:
            reward = -self.cost if go else 0.0
            self.collisions += len(go) > 1
        self.score += self.gamma**self.t * reward
        self.t += 1
        end = bool(self.passed.all()) or self.t >= self.horizon
        obs = self._observe()
        agents = list(self.agents)
        if end:
            self.agents = []
        return (
            obs,
            dict.fromkeys(agents, reward),
            dict.fromkeys(agents, end),
            dict.fromkeys(agents, False),
            {a: {} for a in agents},
        )

    def _observe(self) -> dict:
        pairs = np.stack([self.w, self.passed], axis=1).astype(np.float32)  # (n, 2)
        obs = np.empty((self.n, 2 * self.n + 1), np.float32)
        obs[:, :-1] = pairs[self._orders].reshape(self.n, -1)  # own pair first, then i+1, ...
        obs[:, -1] = self.t / self.horizon
        masks = np.ones((self.n, 2), np.int8)
        masks[:, GO] = ~self.passed
        return {
            a: {"observation": obs[i], "action_mask": masks[i]}
            for i, a in enumerate(self.possible_agents)
        }

    def state(self) -> np.ndarray:
        return np.concatenate([self.w, self.passed, [self.t / self.horizon]]).astype(np.float32)

    def optimum(self) -> float:
        """The best discounted team return of this episode: max over the orders of passing
        one agent per step (collisions and idle steps only lose)."""
        d = self.decay * self.gamma
        return max(
            sum(self.w[i] * d**k for k, i in enumerate(order))
            for order in itertools.permutations(range(self.n))
        )

    def episode_stats(self) -> dict:
        """Summary of the episode so far (the rollout adds it to its statistics)."""
        return {
            "collisions": self.collisions,
            "collided": self.collisions > 0,
            "success": float(self.passed.mean()),
            "score": self.score,
            "optimum": self.optimum(),
        }


@dataclass(frozen=True)
class SlotSpec:
    """A picklable factory of :class:`SlotEnv` (for the trainer's ``env_fn``)."""

    n: int = 3

    def __call__(self) -> SlotEnv:
        return SlotEnv(self.n)


# ------------------------------------------------------------ scripted policies
def by_weight(obs: dict) -> dict:
    """The optimum: an agent goes iff it is the heaviest of those still waiting."""
    out = {}
    for a, o in obs.items():
        x = o["observation"][:-1].reshape(-1, 2)
        waiting = x[:, 1] == 0
        out[a] = GO if waiting[0] and x[0, 0] >= x[waiting, 0].max() else WAIT
    return out


def by_index(obs: dict) -> dict:
    """Turn-taking by agent index, blind to the weights (collision-free, not optimal)."""
    out = {}
    for a, o in obs.items():
        i = int(a.rsplit("_", 1)[1])
        x = o["observation"][:-1].reshape(-1, 2)
        n = len(x)
        first = min((i + k) % n for k in range(n) if x[k, 1] == 0) if x[0, 1] == 0 else -1
        out[a] = GO if first == i else WAIT
    return out


def all_go(obs: dict) -> dict:
    """The greedy trap: every waiting agent goes."""
    return {a: GO if o["action_mask"][GO] else WAIT for a, o in obs.items()}


def play(env: SlotEnv, policy, seed: int) -> tuple[float, float]:
    """(score, optimum) of one episode of ``policy`` (observations -> actions)."""
    obs, _ = env.reset(seed=seed)
    while env.agents:
        obs, *_ = env.step(policy(obs))
    return env.score, env.optimum()
