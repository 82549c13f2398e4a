"""The multi-agent CAV environment: a PettingZoo ``ParallelEnv`` (SPEC 3).

One ``step`` is one decision period. Inside it, every control tick reads like the block diagram:

    error = noise.error(t)                  # others perturbed, ego exact
    refs  = planner.references(...)         # z(x_i, a_i)
    res   = controller.control(scene)       # perceived state in, command out
    world.step(commands, control_period)    # truth model, physics substeps, collisions

then the observations are built from the last perceived state and the rewards from the truth.

Fast path: when the controller offers a :class:`~safe_rmm.control.base.FastLaw` (the lane-keeping
controller does) and the HDVs need no Python (no MOBIL), all ticks of a decision period run in one
numba call, :func:`~safe_rmm.control.closed_loop.run_decision`, built from the same kernels in the
same order (same numbers bit for bit; ``CavEnv(..., fused=False)`` forces the generic path).
"""

from __future__ import annotations

import functools

import numpy as np
from gymnasium import spaces
from numba import njit
from pettingzoo import ParallelEnv

from safe_rmm.control.base import Controller, ControlResult, FastLaw, Scene
from safe_rmm.control.closed_loop import can_fuse, run_fused
from safe_rmm.control.lane_reports import lane_reports
from safe_rmm.control.lanes import lane_table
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
_DEFAULT = ControlResult(np.zeros(2))
_FAST_INFO = {"status": _DEFAULT.status, "fallback": _DEFAULT.fallback,
              "solve_time": _DEFAULT.solve_time, **_DEFAULT.info}  # what a FastLaw reports


@functools.lru_cache(maxsize=16)
def _layout(scenario_cfg) -> Layout:
    return SCENARIOS[scenario_cfg.name].layout(scenario_cfg)


@njit(cache=True)
def _others(error, cav_idx):
    """(n_cav, n - 1, 4): each CAV's error on every vehicle but itself, in world order."""
    m, n = error.shape[0], error.shape[1]
    out = np.empty((m, n - 1, 4))
    for k in range(m):
        out[k, : cav_idx[k]] = error[k, : cav_idx[k]]
        out[k, cav_idx[k] :] = error[k, cav_idx[k] + 1 :]
    return out


@njit(cache=True)
def _own_inputs(progress, last, done, arrived, speed_sum, ticks, speed_limit, lane, cav_idx,
                hits, fallback):
    """Inputs of :func:`~safe_rmm.env.reward.own_terms` over one step, (5, n_cav), zero for CAVs
    already done: v / v_limit, progress gain, new arrival (1.0; also set in ``arrived``),
    collision onsets, fallback share."""
    out = np.zeros((5, progress.shape[0]))
    for k in range(progress.shape[0]):
        if done[k]:
            continue
        out[0, k] = speed_sum[k] / ticks / speed_limit[lane[cav_idx[k]]]
        out[1, k] = max(progress[k] - last[k], 0.0)
        if progress[k] >= 1.0:
            out[2, k] = 1.0
            arrived[k] = True
        out[3, k], out[4, k] = hits[k], fallback[k]
    return out


@njit(cache=True)
def _ego(state, s, d, lane, cav_idx, start_s, dest_s, changing, speed_limit, stop_s, has_signal,
         lane_width, pos_scale, vel_scale, a_max, time_frac):
    """The exact ego features (n_cav, N_EGO) (see :mod:`safe_rmm.env.observation` for their order
    and scales); column 0 is the route progress in [0, 1]."""
    m = cav_idx.shape[0]
    out = np.empty((m, obs_mod.N_EGO))
    for k in range(m):
        i, ln = cav_idx[k], lane[cav_idx[k]]
        v, cos, sin = state[i, 3], np.cos(state[i, 2]), np.sin(state[i, 2])
        out[k, 0] = min(max((s[i] - start_s[k]) / (dest_s[k] - start_s[k]), 0.0), 1.0)
        out[k, 1] = (dest_s[k] - s[i]) / 100.0
        out[k, 2] = v / speed_limit[ln]
        out[k, 3], out[k, 4] = v * cos / vel_scale, v * sin / vel_scale
        out[k, 5] = state[i, 4] / a_max
        out[k, 6], out[k, 7] = cos, sin
        out[k, 8] = d[i] / lane_width
        out[k, 9] = 1.0 if changing[k] else 0.0
        out[k, 10] = max(stop_s[ln] - s[i], 0.0) / pos_scale if has_signal else 0.0
        out[k, 11] = time_frac
    return out


class CavEnv(ParallelEnv):
    """CAVs as agents in one scenario, with a noise model and a low-level controller.

    Args:
        cfg: the validated run configuration.
        noise: name of the uncertainty model (``none``, ``rand``, ``err_t``, ``err_v``).
        controller: low-level controller (default: :class:`LaneKeepingController`).
        seed: seed of the first episode (``reset(seed=...)`` overrides it).
        fused: allow the fused fast path when the controller offers one.
    """

    metadata = {"name": "safe_rmm_v0", "render_modes": ["rgb_array"], "is_parallelizable": True}

    def __init__(self, cfg: Config, noise: str = "none", controller: Controller | None = None,
                 seed: int | None = None, render_mode: str | None = "rgb_array",
                 fused: bool = True) -> None:
        self.cfg, self.noise_name, self.fused = cfg, noise, fused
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
        self.lanes = lane_table(self.layout.road)
        stops = self.layout.signal.stop_s if self.layout.signal is not None else {}
        self._stop_s = np.array([stops.get(i, 0.0) for i in range(len(self.layout.road.lanes))])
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
        # the second stream is reserved for stochastic HDV behaviour (SUMO's seed in the sumo
        # backend; unused by today's built-in drivers)
        spawn_ss, drivers_ss, noise_ss, ctrl_ss = self.episode_seed.spawn(4)
        cfg = self.cfg
        sp = self.scenario.spawn(cfg.scenario, self.layout, np.random.default_rng(spawn_ss),
                                 cfg.vehicle)
        hdv = np.nonzero(sp.kind == HDV)[0]
        if cfg.env.backend == "sumo":  # HDVs driven by SUMO (safe_rmm.sumo); not fusable
            from safe_rmm.sumo.backend import SumoWorld

            world = SumoWorld.spawn(self.layout, cfg, sp, int(drivers_ss.generate_state(1)[0]))
        else:
            drivers = HdvDrivers(hdv, sp.behaviour, sp.v_des, sp.stop_go, cfg.drivers)
            world = World(self.layout.road, cfg.vehicle, sp.state, sp.kind, sp.lane, drivers,
                          cfg.env.substep, self.layout.road.lanes[0].width)
        self.world = world
        self.spawn = sp
        n_cav = len(self.possible_agents)
        self.planner = Planner(cfg.planner, cfg.vehicle.a_max, n_cav)
        self.noise.reset(np.random.default_rng(noise_ss), world.cav_idx, world.n)
        self.controller.reset(n_cav, int(ctrl_ss.generate_state(1)[0]))
        self.agents = list(self.possible_agents)
        self.done = np.zeros(n_cav, dtype=bool)
        self.arrived = np.zeros(n_cav, dtype=bool)
        self._is_hdv = (world.kind == HDV).astype(float)
        self.steps = 0
        self._perceive(self.noise.error(world.time))
        self.last_results = []
        self.progress, ego = self._ego()
        obs = self._observations(ego)
        errors = _others(self.error, world.cav_idx)
        return obs, {a: {"perception_error": errors[k]} for k, a in enumerate(self.agents)}

    # ------------------------------------------------------------------- step
    def step(self, actions: dict):
        for k, agent in enumerate(self.possible_agents):
            act = int(actions.get(agent, 0)) if not self.done[k] else 0
            self.planner.set_action(self.world, k, act)
        law = self.controller.fast_law() if self.fused else None
        if law is not None and can_fuse(self.world):
            fallback, speed_sum, hits = self._ticks_fused(law)
        else:
            fallback, speed_sum, hits = self._ticks()
        self.steps += 1
        return self._finish_step(fallback, speed_sum, hits)

    def _ticks(self):
        """The generic path: the controller, then the truth model, once per control tick."""
        world, env_cfg = self.world, self.cfg.env
        n_cav, ticks = len(self.possible_agents), env_cfg.ticks_per_decision
        fallback_ticks, speed_sum, hits = np.zeros(n_cav), np.zeros(n_cav), np.zeros(n_cav)
        for _ in range(ticks):
            results = self.controller.control(self._scene())
            fallback_ticks += [r.fallback for r in results]
            for c in world.step(np.array([r.u for r in results]), env_cfg.control_period):
                for v in (c.i, c.j):
                    if world.cav_pos[v] >= 0:
                        hits[world.cav_pos[v]] += 1
            self.planner.update(world)
            self._perceive(self.noise.error(world.time))
            speed_sum += world.state[world.cav_idx, 3]
            self.last_results = results
        return fallback_ticks / ticks, speed_sum, hits

    def _ticks_fused(self, law: FastLaw):
        """The fast path: the same ticks in one numba call (a fast law never falls back)."""
        env_cfg = self.cfg.env
        speed_sum, hits, u, times = run_fused(self.world, self.planner, law,
                                              env_cfg.ticks_per_decision, env_cfg.control_period)
        for t in times:  # the noise stream advances once per tick, as in the generic path
            error = self.noise.error(t)
        self._perceive(error)
        self._fast_u, self._results = u, None  # ControlResults are built only when asked for
        return np.zeros(len(u)), speed_sum, hits

    def _finish_step(self, fallback, speed_sum, hits):
        cfg, world = self.cfg, self.world
        last = self.progress
        self.progress, ego = self._ego()
        own = _own_inputs(self.progress, last, self.done, self.arrived, speed_sum,
                          cfg.env.ticks_per_decision, self.lanes.speed_limit, world.lane,
                          world.cav_idx, hits, fallback)
        terms = mix(cfg.reward, own_terms(cfg.reward, *own))
        per_agent = list(zip(*(terms[t].tolist() for t in TERMS), strict=True))
        crashed = world.crashed[world.cav_idx].tolist()
        arrived, progress = self.arrived.tolist(), self.progress.tolist()
        timeout = world.time >= cfg.scenario.episode_time - 1e-9
        obs = self._observations(ego)
        errors = _others(self.error, world.cav_idx)
        rewards, terminations, truncations, infos = {}, {}, {}, {}
        for k, agent in enumerate(self.possible_agents):
            if self.done[k]:
                continue
            rewards[agent] = float(sum(per_agent[k]))
            terminations[agent] = crashed[k] or arrived[k]
            truncations[agent] = timeout and not terminations[agent]
            infos[agent] = {"reward_terms": dict(zip(TERMS, per_agent[k], strict=True)),
                            "perception_error": errors[k], "controller": self._ctrl_info(k),
                            "crashed": crashed[k], "arrived": arrived[k],
                            "progress": progress[k]}
            if terminations[agent] or timeout:
                self.done[k] = True
        self.agents = [a for k, a in enumerate(self.possible_agents) if not self.done[k]]
        return obs, rewards, terminations, truncations, infos

    # ---------------------------------------------------------------- helpers
    def _perceive(self, error: np.ndarray) -> None:
        """Set ``truth`` (n, 4) = (x, y, vx, vy) and ``perceived`` = truth + ``error``."""
        self.error, self.truth = error, self.world.truth()
        self.perceived = self.truth[None, :, :] + error

    def _scene(self) -> Scene:
        world = self.world
        idx = world.cav_idx
        reports = lane_reports(world) if self.controller.wants_lane_reports else None
        return Scene(world.state[idx], idx, world.lane[idx], world.s[idx], world.d[idx],
                     self.perceived, world.kind, world.length, world.width,
                     self.planner.references(world), world.road, world.time, self.cfg.vehicle,
                     reports)

    def _ego(self) -> tuple[np.ndarray, np.ndarray]:
        """(n_cav,) route progress and (n_cav, N_EGO) exact ego features."""
        world, cfg = self.world, self.cfg
        ego = _ego(world.state, world.s, world.d, world.lane, world.cav_idx, self.spawn.start_s,
                   self.spawn.dest_s, self.planner.changing, self.lanes.speed_limit,
                   self._stop_s, self.layout.signal is not None, world.lane_width,
                   cfg.observation.pos_scale, cfg.observation.vel_scale, cfg.vehicle.a_max,
                   world.time / cfg.scenario.episode_time)
        return ego[:, 0].copy(), ego

    def _observations(self, ego: np.ndarray) -> dict:
        idx = self.world.cav_idx
        feats = obs_mod.observe(self.cfg.observation, self.truth[idx], idx, self.perceived,
                                self._is_hdv, ego)
        masks = self.planner.masks(self.world)
        if type(self.controller).action_mask is not Controller.action_mask:
            scene = self._scene()  # the controller restricts the actions (MCP's shield)
            masks = [m if self.done[k] else self.controller.action_mask(scene, k, m)
                     for k, m in enumerate(masks)]
        return {a: {"observation": feats[k], "action_mask": masks[k]}
                for k, a in enumerate(self.possible_agents) if not self.done[k]}

    @property
    def last_results(self) -> list[ControlResult]:
        """The controller's results of the last control tick, one per CAV ([] before a step)."""
        if self._results is None:
            self._results = [ControlResult(row) for row in self._fast_u]
        return self._results

    @last_results.setter
    def last_results(self, results: list[ControlResult]) -> None:
        self._results = results

    def _ctrl_info(self, k: int) -> dict:
        """``infos[agent]["controller"]``: how the last command of CAV ``k`` was obtained."""
        if self._results is None:  # fast path: a plain ControlResult, without building it
            return dict(_FAST_INFO)
        if not self._results:
            return {}
        res = self._results[k]
        return {"status": res.status, "fallback": res.fallback, "solve_time": res.solve_time,
                **res.info}

    # ---------------------------------------------------------- state/render
    def state(self) -> np.ndarray:
        """Global state for a centralised critic, (n_vehicles * 9 + 1,) float32, true values."""
        world, vs, ps = self.world, self.cfg.observation.vel_scale, 100.0
        st, out = world.state, np.empty(world.n * STATE_PER_VEHICLE + 1, dtype=np.float32)
        per = out[:-1].reshape(world.n, STATE_PER_VEHICLE)
        per[:, 0], per[:, 1] = st[:, 0] / ps, st[:, 1] / ps
        per[:, 2], per[:, 3] = self.truth[:, 2] / vs, self.truth[:, 3] / vs
        per[:, 4], per[:, 5] = np.cos(st[:, 2]), np.sin(st[:, 2])
        per[:, 6], per[:, 7], per[:, 8] = self._is_hdv, world.crashed, 0.0
        per[world.cav_idx, 8] = self.progress
        out[-1] = world.time / self.cfg.scenario.episode_time
        return out

    def render(self):
        from safe_rmm.env.render import render_frame

        return render_frame(self)

    def close(self) -> None:
        close = getattr(self.world, "close", None)  # the SUMO backend ends its simulation
        if close is not None:
            close()
