"""Scripted crossing-order policies for the coordinated action set (issue 16):
``first_come`` (first come, first served, from the observation alone) and ``order_oracle``
(a future-knowing search over CAV crossing orders). Both keep ``KEEP_LANE_MAX`` as the base
action and only choose the intent level (:mod:`safe_rmm.control.order`).
"""

from __future__ import annotations

import math
import time

import numpy as np

from safe_rmm.baselines.order_search import Order, Result, Rollout, ranks_of, search
from safe_rmm.control.actions import KEEP_LANE_MAX
from safe_rmm.control.order import recording
from safe_rmm.env.observation import N_EGO, PER_CONFLICT, PER_OTHER, n_lane_end


def _needs_coordinated(env, who: str) -> None:
    if not env.cfg.planner.coordinated:
        raise ValueError(f"{who} needs planner.action_set = coordinated")


class FirstCome:
    """First come, first served from the observation: a CAV yields (top level) when an
    observed CAV that shares a conflict ahead with it reaches that point earlier, at its
    current speed (ETA = distance / max(speed, ``v_floor``); its straight-line distance to the
    point, the ego's along its lane); otherwise it goes (level 0). Ties go (the order's index
    rule breaks them). Needs ``observation.conflict_features``.
    """

    name = "first_come"

    def __init__(self, env, v_floor: float = 1.0) -> None:
        _needs_coordinated(env, "first_come")
        obs = env.cfg.observation
        if not obs.conflict_features:
            raise ValueError("first_come needs observation.conflict_features = true")
        self.obs, self.v_floor = obs, v_floor
        self.start = n_lane_end(obs)
        self.n_base = env.cfg.planner.n_base
        self.yield_level = env.cfg.planner.intent_levels - 1

    def reset(self, seed: int | None = None) -> None:
        pass

    def act(self, observations: dict) -> dict:
        return {a: self.choose(ob["observation"]) for a, ob in observations.items()}

    def choose(self, x: np.ndarray) -> int:
        """One agent's action from its observation ``x`` (F,)."""
        return KEEP_LANE_MAX + self.n_base * (self.yield_level if self.yields(x) else 0)

    def yields(self, x: np.ndarray) -> bool:
        """True when an observed CAV reaches a shared conflict point before the ego."""
        o, vs, ps = self.obs, self.obs.vel_scale, self.obs.pos_scale
        ego_v = np.array([x[3], x[4]]) * vs  # world frame
        for r in range(o.n_neighbours):
            slot, c = N_EGO + PER_OTHER * r, self.start + PER_CONFLICT * r
            if x[slot] <= 0.0 or x[slot + 5] > 0.0 or x[c] <= 0.0:
                continue  # absent, an HDV (outside the order), or no shared conflict
            rel = np.array([x[slot + 3], x[slot + 4]]) * vs
            if o.frame == "ego":
                v_j = np.hypot(np.hypot(*ego_v) + rel[0], rel[1])
            else:
                v_j = np.hypot(*(ego_v + rel))
            eta_ego = x[c + 1] * ps / max(np.hypot(*ego_v), self.v_floor)
            eta_j = x[c + 2] * ps / max(v_j, self.v_floor)
            if eta_j < eta_ego:
                return True
        return False


class FixedOrder:
    """Plays one CAV crossing order: CAV k at intent level ``rank[k]`` all episode (needs
    ``planner.intent_levels >= n_cavs`` to express any order)."""

    name = "fixed_order"

    def __init__(self, env, rank) -> None:
        self.rank, self.n_base = [int(r) for r in rank], env.cfg.planner.n_base

    def reset(self, seed: int | None = None) -> None:
        pass

    def act(self, observations: dict) -> dict:
        return {
            a: KEEP_LANE_MAX + self.n_base * self.rank[int(a.split("_")[1])] for a in observations
        }


def rollout_value(env, policy, seed) -> float:
    """One episode of ``policy`` on ``env`` from ``seed``: the mean over CAVs of the discounted
    velocity + destination terms (the evaluation's efficiency return), -inf when a collision
    involves a CAV."""
    return rollout(env, policy, seed)[0]


def rollout(env, policy, seed) -> tuple[float, set[int]]:
    """(:func:`rollout_value`, world indices of the CAVs whose *go* was refused at a tick)."""
    obs, _ = env.reset(seed=seed)
    policy.reset(seed)
    eff, disc, gamma = dict.fromkeys(env.possible_agents, 0.0), 1.0, env.cfg.env.gamma
    refused: set[int] = set()
    cav_of = dict(zip(env.possible_agents, env.world.cav_idx.tolist(), strict=True))
    while env.agents:
        obs, _, _, _, infos = env.step(policy.act(obs))
        for agent, info in infos.items():
            terms = info["reward_terms"]
            eff[agent] += disc * (terms["velocity"] + terms["destination"])
            if info.get("controller", {}).get("intent") == "refused":
                refused.add(cav_of[agent])
        disc *= gamma
    cav = set(env.world.cav_idx.tolist())
    if any(c.i in cav or c.j in cav for c in env.world.collisions):
        return -math.inf, refused
    return float(np.mean(list(eff.values()))), refused


class OrderOracle:
    """Knows the future: for each episode it plays candidate crossing orders of the CAVs from
    the episode's start with the truth (a twin environment on the same seed: same spawn, same
    noise draws, so a candidate's rollout *is* its outcome), keeps only collision-free ones,
    and plays the best by efficiency return. The index order (what ``keep_lane_max`` plays)
    and the ``first_come`` rule are always candidates, so the oracle is never below either on
    an episode where that one is collision-free.

    Search (:func:`~safe_rmm.baselines.order_search.search`): the index order and the
    first-come order of the spawn (ETA to the first conflict), a pair-swap local search from
    the better, then every other permutation; an order whose episode provably replays one
    already simulated costs no rollout. It is exact (the best of all ``n_cavs!`` orders) when
    the permutations run out within ``budget`` rollouts, else a lower bound on the best order.
    ``sweep`` False stops after the local search. Needs ``planner.intent_levels >= n_cavs``.
    ``last_search`` holds the rollouts, the orders
    covered, whether the search was exact, and the seconds of the last episode's search.
    """

    name = "order_oracle"

    def __init__(self, env, budget: int = 24, sweep: bool = True) -> None:
        _needs_coordinated(env, "order_oracle")
        n = env.cfg.scenario.n_cavs
        if env.cfg.planner.intent_levels < n:
            raise ValueError(f"order_oracle needs planner.intent_levels >= n_cavs ({n})")
        self.env, self.budget, self.n, self.sweep = env, budget, n, sweep
        self.twin = None
        self._values: dict = {}
        self.play = FixedOrder(env, range(n))
        self.last_search: dict = {}

    def reset(self, seed: int | None = None) -> None:
        t0 = time.perf_counter()
        res = self.search(seed)
        best = res.order
        rule = self.value("first_come", seed)
        if rule > res.value:
            best = "first_come"
        self.play = self.plan(best)
        self.last_search = {
            "rollouts": res.rollouts + 1,
            "covered": res.covered,
            "exact": res.exact,
            "seconds": time.perf_counter() - t0,
            "order": best if isinstance(best, str) else list(best),
        }

    def act(self, observations: dict) -> dict:
        return self.play.act(observations)

    def _twin(self):
        if self.twin is None:
            from safe_rmm.control.registry import fresh_controller
            from safe_rmm.env.cav_env import CavEnv

            e = self.env
            self.twin = CavEnv(e.cfg, e.noise_name, fresh_controller(e.controller), fused=e.fused)
        return self.twin

    def plan(self, order):
        """The policy playing ``order`` (a tuple of CAV indices, or ``"first_come"``)."""
        if order == "first_come":
            return FirstCome(self.env)
        return FixedOrder(self.env, ranks_of(order))

    def value(self, order, seed) -> float:
        """Efficiency return of ``order`` on episode ``seed`` (-inf if any CAV collides),
        cached per episode."""
        key = (seed, order)
        if key not in self._values:
            self._values = {k: v for k, v in self._values.items() if k[0] == seed}
            self._values[key] = rollout_value(self._twin(), self.plan(order), seed)
        return self._values[key]

    def simulate(self, order: Order, seed) -> Rollout:
        """One rollout of ``order`` on episode ``seed`` with its order questions logged."""
        twin = self._twin()
        with recording() as log:
            value, refused = rollout(twin, self.plan(order), seed)
        self._values = {k: v for k, v in self._values.items() if k[0] == seed}
        self._values[(seed, order)] = value
        levels = self.env.cfg.planner.intent_levels
        return Rollout.of(order, value, log, refused, twin.world.cav_idx, levels)

    def search(self, seed) -> Result:
        """The best order of episode ``seed`` (:func:`~safe_rmm.baselines.order_search.search`)."""
        seeds = (self.arrival_order(seed),)
        world_of = np.asarray(self._twin().world.cav_idx, dtype=np.int64)
        levels = self.env.cfg.planner.intent_levels
        return search(
            self.n,
            lambda o: self.simulate(o, seed),
            world_of,
            levels,
            self.budget,
            seeds,
            sweep=self.sweep,
        )

    def arrival_order(self, seed) -> tuple[int, ...]:
        """The CAVs by ETA (distance / speed, truth at spawn) to their first conflict point."""
        twin = self._twin()
        twin.reset(seed=seed)
        w, road = twin.world, twin.world.road
        eta = []
        for k, i in enumerate(w.cav_idx):
            pts = [s_e for _o, s_e, _s in road.conflicts_of(int(w.lane[i])) if s_e > w.s[i]]
            d = (min(pts) if pts else road.lanes[int(w.lane[i])].length) - w.s[i]
            eta.append((d / max(w.state[i, 3], 1.0), k))
        return tuple(k for _, k in sorted(eta))
