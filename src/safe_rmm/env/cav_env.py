"""The multi-agent CAV environment: a PettingZoo ``ParallelEnv`` (SPEC 3).

One ``step`` is one decision period. Inside it, every control tick reads like the block diagram:

    error = noise.error(t)                  # others perturbed, ego exact
    refs  = planner.reference(...)          # z(x_i, a_i)
    res   = controller.control(scene)       # perceived state in, command out
    world.step(commands, control_period)    # truth model, physics substeps, collisions

then the observations are built from the last perceived state and the rewards from the truth.
"""

from __future__ import annotations

import functools

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from safe_rmm.control.base import Controller, ControlResult, Scene
from safe_rmm.control.planner import Planner
from safe_rmm.control.simple import LaneKeepingController
from safe_rmm.env import observation as obs_mod
from safe_rmm.env.noise import make_noise
from safe_rmm.env.reward import TERMS, mix, own_terms
from safe_rmm.scenarios import SCENARIOS, Layout
from safe_rmm.settings import Config
from safe_rmm.sim.drivers import HdvDrivers
from safe_rmm.sim.world import HDV, World

STATE_PER_VEHICLE = 9


@functools.lru_cache(maxsize=16)
def _layout(scenario_cfg) -> Layout:
    return SCENARIOS[scenario_cfg.name].layout(scenario_cfg)


class CavEnv(ParallelEnv):
    """CAVs as agents in one scenario, with a noise model and a low-level controller.

    Args:
        cfg: the validated run configuration.
        noise: name of the uncertainty model (``none``, ``rand``, ``err_t``, ``err_v``).
        controller: low-level controller (default: :class:`LaneKeepingController`).
        seed: seed of the first episode (``reset(seed=...)`` overrides it).
    """

    metadata = {"name": "safe_rmm_v0", "render_modes": ["rgb_array"], "is_parallelizable": True}

    def __init__(self, cfg: Config, noise: str = "none", controller: Controller | None = None,
                 seed: int | None = None, render_mode: str | None = "rgb_array") -> None:
        self.cfg, self.noise_name = cfg, noise
        self.noise = make_noise(noise, cfg.noise)
        self.controller = controller or LaneKeepingController()
        self.render_mode = render_mode
        self.layout = _layout(cfg.scenario)
        self.scenario = SCENARIOS[cfg.scenario.name]
        n_cav = cfg.scenario.n_cavs
        self.possible_agents = [f"cav_{i}" for i in range(n_cav)]
        self.agents: list[str] = []
        self.decision_period = cfg.env.decision_period
        self.n_vehicles = n_cav + cfg.scenario.n_hdvs
        self.n_actions = Planner(cfg.planner, cfg.vehicle.a_max, 1).n_actions
        self._obs_space = spaces.Dict({
            "observation": spaces.Box(-np.inf, np.inf, (obs_mod.n_features(cfg.observation),),
                                      np.float32),
            "action_mask": spaces.Box(0, 1, (self.n_actions,), np.int8),
        })
        self._act_space = spaces.Discrete(self.n_actions)
        self.state_space = spaces.Box(-np.inf, np.inf,
                                      (self.n_vehicles * STATE_PER_VEHICLE + 1,), np.float32)
        self._root = np.random.SeedSequence(seed)
        self.world: World | None = None

    # ----------------------------------------------------------------- spaces
    def observation_space(self, agent: str) -> spaces.Space:
        return self._obs_space

    def action_space(self, agent: str) -> spaces.Space:
        return self._act_space

    @property
    def sim_time(self) -> float:
        return self.world.time if self.world is not None else 0.0

    # ------------------------------------------------------------------ reset
    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._root = np.random.SeedSequence(seed)
        self.episode_seed = self._root.spawn(1)[0]
        spawn_ss, driver_ss, noise_ss, ctrl_ss = self.episode_seed.spawn(4)
        cfg = self.cfg
        sp = self.scenario.spawn(cfg.scenario, self.layout, np.random.default_rng(spawn_ss),
                                 cfg.vehicle)
        hdv = np.nonzero(sp.kind == HDV)[0]
        drivers = HdvDrivers(hdv, sp.behaviour, sp.v_des, sp.stop_go, cfg.drivers)
        self.world = World(self.layout.road, cfg.vehicle, sp.state, sp.kind, sp.lane, drivers,
                           cfg.env.substep, self.layout.road.lanes[0].width)
        self.spawn = sp
        n_cav = len(self.possible_agents)
        self.planner = Planner(cfg.planner, cfg.vehicle.a_max, n_cav)
        self.noise.reset(np.random.default_rng(noise_ss), self.world.cav_idx, self.world.n)
        self.controller.reset(n_cav, int(ctrl_ss.generate_state(1)[0]))
        self.driver_rng = np.random.default_rng(driver_ss)
        self.agents = list(self.possible_agents)
        self.done = np.zeros(n_cav, dtype=bool)
        self.arrived = np.zeros(n_cav, dtype=bool)
        self.progress = self._progress()
        self.steps = 0
        self._perceive()
        self.last_results: list[ControlResult] = []
        obs = self._observations()
        infos = {a: {"perception_error": self._perception_error(k)}
                 for k, a in enumerate(self.agents)}
        return obs, infos

    # ------------------------------------------------------------------- step
    def step(self, actions: dict):
        cfg, world = self.cfg, self.world
        n_cav = len(self.possible_agents)
        for k, agent in enumerate(self.possible_agents):
            act = int(actions.get(agent, 0)) if not self.done[k] else 0
            self.planner.set_action(world, k, act)
        fallback_ticks = np.zeros(n_cav)
        speed_sum = np.zeros(n_cav)
        hits = np.zeros(n_cav)
        ticks = cfg.env.ticks_per_decision
        for _ in range(ticks):
            results = self.controller.control(self._scene())
            u = np.array([r.u for r in results])
            fallback_ticks += [r.fallback for r in results]
            for c in world.step(u, cfg.env.control_period):
                for v in (c.i, c.j):
                    if world.kind[v] != HDV:
                        hits[np.searchsorted(world.cav_idx, v)] += 1
            self.planner.update(world)
            self._perceive()
            speed_sum += world.state[world.cav_idx, 3]
            self.last_results = results
        self.steps += 1
        return self._finish_step(fallback_ticks / ticks, speed_sum / ticks, hits)

    def _finish_step(self, fallback_share, mean_speed, hits):
        cfg, world = self.cfg, self.world
        active = ~self.done
        progress = self._progress()
        gain = np.clip(progress - self.progress, 0.0, None) * active
        self.progress = progress
        newly_arrived = active & (progress >= 1.0)
        self.arrived |= newly_arrived
        limit = np.array([world.road.lanes[world.lane[i]].speed_limit for i in world.cav_idx])
        own = own_terms(cfg.reward, mean_speed / limit * active, gain, newly_arrived,
                        hits * active, fallback_share * active)
        terms = mix(cfg.reward, own)
        crashed = world.crashed[world.cav_idx]
        timeout = world.time >= cfg.scenario.episode_time - 1e-9
        obs = self._observations()
        rewards, terminations, truncations, infos = {}, {}, {}, {}
        for k, agent in enumerate(self.possible_agents):
            if self.done[k]:
                continue
            rewards[agent] = float(sum(terms[t][k] for t in TERMS))
            terminations[agent] = bool(crashed[k] or self.arrived[k])
            truncations[agent] = bool(timeout and not terminations[agent])
            infos[agent] = self._info(k, terms)
        self.done |= crashed | self.arrived | timeout
        self.agents = [a for k, a in enumerate(self.possible_agents) if not self.done[k]]
        return {a: obs[a] for a in rewards}, rewards, terminations, truncations, infos

    # ---------------------------------------------------------------- helpers
    def _progress(self) -> np.ndarray:
        s = self.world.s[self.world.cav_idx]
        span = self.spawn.dest_s - self.spawn.start_s
        return np.clip((s - self.spawn.start_s) / span, 0.0, 1.0)

    def _perceive(self) -> None:
        world = self.world
        v, psi = world.state[:, 3], world.state[:, 2]
        self.truth = np.stack([world.state[:, 0], world.state[:, 1],
                               v * np.cos(psi), v * np.sin(psi)], axis=1)
        self.error = self.noise.error(world.time)
        self.perceived = self.truth[None, :, :] + self.error

    def _scene(self) -> Scene:
        world = self.world
        idx = world.cav_idx
        refs = [self.planner.reference(world, k) for k in range(len(idx))]
        return Scene(world.state[idx].copy(), idx, world.lane[idx], world.s[idx], world.d[idx],
                     self.perceived, world.kind, world.length, world.width, refs, world.road,
                     world.time, self.cfg.vehicle)

    def _ego_features(self) -> np.ndarray:
        world, cfg = self.world, self.cfg
        idx = world.cav_idx
        st = world.state[idx]
        lanes = world.road.lanes
        limit = np.array([lanes[world.lane[i]].speed_limit for i in idx])
        stop = np.zeros(len(idx))
        if self.layout.signal is not None:
            stop_s = np.array([self.layout.signal.stop_s.get(int(world.lane[i]), 0.0) for i in idx])
            stop = np.clip(stop_s - world.s[idx], 0.0, None) / cfg.observation.pos_scale
        vs = cfg.observation.vel_scale
        return np.stack([
            self.progress, (self.spawn.dest_s - world.s[idx]) / 100.0, st[:, 3] / limit,
            st[:, 3] * np.cos(st[:, 2]) / vs, st[:, 3] * np.sin(st[:, 2]) / vs,
            st[:, 4] / cfg.vehicle.a_max, np.cos(st[:, 2]), np.sin(st[:, 2]),
            world.d[idx] / world.lane_width, self.planner.changing.astype(float), stop,
            np.full(len(idx), world.time / cfg.scenario.episode_time),
        ], axis=1)

    def _observations(self) -> dict:
        world = self.world
        idx = world.cav_idx
        feats = obs_mod.observe(self.cfg.observation, self.truth[idx], idx, self.perceived,
                                (world.kind == HDV).astype(float), self._ego_features())
        return {a: {"observation": feats[k], "action_mask": self.planner.mask(world, k)}
                for k, a in enumerate(self.possible_agents) if not self.done[k]}

    def _perception_error(self, k: int) -> np.ndarray:
        keep = np.arange(self.world.n) != self.world.cav_idx[k]
        return self.error[k][keep].copy()

    def _info(self, k: int, terms: dict) -> dict:
        res = self.last_results[k] if self.last_results else None
        ctrl = {"status": res.status, "fallback": res.fallback, "solve_time": res.solve_time,
                **res.info} if res else {}
        return {
            "reward_terms": {t: float(terms[t][k]) for t in TERMS},
            "perception_error": self._perception_error(k),
            "controller": ctrl,
            "crashed": bool(self.world.crashed[self.world.cav_idx[k]]),
            "arrived": bool(self.arrived[k]),
            "progress": float(self.progress[k]),
        }

    # ---------------------------------------------------------- state/render
    def state(self) -> np.ndarray:
        """Global state for a centralised critic, (n_vehicles * 9 + 1,) float32, true values."""
        world, vs, ps = self.world, self.cfg.observation.vel_scale, 100.0
        st = world.state
        prog = np.zeros(world.n)
        prog[world.cav_idx] = self.progress
        per = np.stack([st[:, 0] / ps, st[:, 1] / ps, self.truth[:, 2] / vs, self.truth[:, 3] / vs,
                        np.cos(st[:, 2]), np.sin(st[:, 2]), (world.kind == HDV).astype(float),
                        world.crashed.astype(float), prog], axis=1)
        t = world.time / self.cfg.scenario.episode_time
        return np.concatenate([per.ravel(), [t]]).astype(np.float32)

    def render(self):
        from safe_rmm.env.render import render_frame

        return render_frame(self)

    def close(self) -> None:
        pass
