"""The multi-agent CAV environment: a PettingZoo ``ParallelEnv`` (SPEC 3).

One ``step`` is one decision period and reads like the paper's block diagram (policy -> planner
z(x, a) -> robust MPC-CBF -> vehicle):

    actions                                   # the policy's, checked against the masks
    plan_step(world, planner, actions)        # z(x_i, a_i): references, target lanes
    for each control tick:
        scene = percept + references          # what the CAVs know (safe_rmm.env.perception)
        tick(world, controller, scene, dt, planner)  # controller -> truth model -> planner
        percept = perception.perceive(world)  # noise on the others (ego exact), lane reports
    noise.decide(...)                         # adv_policy: its error for the next decision
    observations from the percept, rewards from the truth

(:mod:`safe_rmm.control.closed_loop` holds ``plan_step`` and ``tick``, :mod:`safe_rmm.env.ticks`
the loop over the ticks; the observations (:mod:`safe_rmm.env.observe`) and the rewards are one
numba call each, :func:`~safe_rmm.env.view.agent_view` and :func:`~safe_rmm.env.reward.
step_terms`; :mod:`safe_rmm.env.step_dicts` makes the per-agent dicts, :mod:`safe_rmm.env.
episode_world` the world at reset and :mod:`safe_rmm.env.spaces` the spaces.)

Fast path (opt-in, ``CavEnv(..., fused=True)`` or ``make_env(..., fused=True)``): when the
controller offers a :class:`~safe_rmm.control.base.FastLaw` (only lane keeping, ``simple``, does)
and the HDVs need no Python (no MOBIL), all ticks of a decision period run in one numba call,
:func:`~safe_rmm.control.fused.run_decision`, built from the same kernels in the same order
(same numbers bit for bit, tests/env/test_fast_path.py; about 3x the decisions per second of lane
keeping, ``bench/sim.py --generic``).
"""

from __future__ import annotations

import functools
from dataclasses import replace

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from safe_rmm.control.base import Controller, ControlResult, FastLaw, Scene
from safe_rmm.control.closed_loop import plan_step
from safe_rmm.control.fused import FusedLoop, can_fuse
from safe_rmm.control.lanes import lane_table
from safe_rmm.control.order import ranks
from safe_rmm.control.planner import Planner
from safe_rmm.control.simple import LaneKeepingController
from safe_rmm.env.action_check import check_actions
from safe_rmm.env.episode_world import build_world
from safe_rmm.env.noise import make_noise
from safe_rmm.env.observe import EpisodeView, observe, views
from safe_rmm.env.perception import Perception
from safe_rmm.env.reward import step_terms, weights
from safe_rmm.env.sections import EnvSections
from safe_rmm.env.spaces import env_spaces
from safe_rmm.env.step_dicts import CavStep, step_dicts
from safe_rmm.env.summary import EpisodeSummary, outcome
from safe_rmm.env.ticks import LoopParts, TickStats, run_ticks, scene_now
from safe_rmm.env.view import critic_state, view_constants
from safe_rmm.scenarios import SCENARIOS, Layout
from safe_rmm.sim.world import HDV, World

_FAST_INFO = ControlResult(np.zeros(2)).as_info()  # what a FastLaw reports


@functools.lru_cache(maxsize=16)
def _layout(scenario_cfg) -> Layout:
    return SCENARIOS[scenario_cfg.name].layout(scenario_cfg)


class CavEnv(ParallelEnv):
    """CAVs as agents in one scenario, with a noise model and a low-level controller.

    Args:
        cfg: the environment's sections of a validated run configuration (:class:`~safe_rmm.env.
            sections.EnvSections`; e.g. the run config :class:`safe_rmm.settings.Config`).
        noise: name of the uncertainty model (:data:`~safe_rmm.env.noise.NOISES`; ``adv_policy``
            needs its probe before the first reset: ``env.noise.set_probe``).
        controller: low-level controller (default: :class:`LaneKeepingController`).
        seed: seed of the first episode (``reset(seed=...)`` overrides it).
        fused: take the fused fast path when the controller offers one (opt-in; same numbers).
    """

    metadata = {"name": "safe_rmm_v0", "render_modes": ["rgb_array"], "is_parallelizable": True}
    check_masks = True  # step refuses masked actions (False: a test sends one on purpose)

    def __init__(
        self,
        cfg: EnvSections,
        noise: str = "none",
        controller: Controller | None = None,
        seed: int | None = None,
        render_mode: str | None = "rgb_array",
        fused: bool = False,
    ) -> None:
        self.cfg, self.noise_name, self.fused = cfg, noise, fused
        self.noise = make_noise(noise, cfg.noise)
        self.controller = controller or LaneKeepingController(cfg.simple)
        ocfg = cfg.observation
        self.perception = Perception(
            self.noise,
            reports=self.controller.wants_lane_reports
            or ocfg.lane_features
            or ocfg.conflict_features,
        )
        self.render_mode = render_mode
        self.layout = _layout(cfg.scenario)
        self.scenario = SCENARIOS[cfg.scenario.name]
        n_cav = cfg.scenario.n_cavs
        self.possible_agents = [f"cav_{i}" for i in range(n_cav)]
        self.agents: list[str] = []
        self.decision_period = cfg.env.decision_period
        self.n_vehicles = n_cav + cfg.scenario.n_hdvs
        self.n_actions = cfg.planner.n_actions
        sp = env_spaces(cfg, self.n_vehicles)  # action_names index-aligned with the actions
        self._obs_space, self._act_space, self.state_space, self.action_names = sp
        self.lanes = lane_table(self.layout.road)
        stops = self.layout.signal.stop_s if self.layout.signal is not None else {}
        self._stop_s = np.array([stops.get(i, 0.0) for i in range(len(self.layout.road.lanes))])
        self._weights = weights(cfg.reward)
        self._root = np.random.SeedSequence(seed)
        self._world: World | None = None
        self._loop: FusedLoop | None = None
        self._results: list[ControlResult] | None = []  # None: built from _fast_u on demand
        self._fast_u = np.zeros((0, 2))

    # ----------------------------------------------------------------- spaces
    def observation_space(self, agent: str) -> spaces.Space:
        self._known(agent)
        return self._obs_space

    def action_space(self, agent: str) -> spaces.Space:
        """``Discrete(n_actions)``; ``.sample(mask=obs[agent]["action_mask"])`` draws an
        allowed action (``self.action_names`` names them)."""
        self._known(agent)
        return self._act_space

    def _known(self, agent: str) -> None:
        if agent not in self.possible_agents:
            raise ValueError(f"unknown agent {agent!r}; the agents are {self.possible_agents}")

    @property
    def sim_time(self) -> float:
        return self._world.time if self._world is not None else 0.0

    @property
    def world(self) -> World:
        """The episode's true world (after :meth:`reset`)."""
        if self._world is None:
            raise RuntimeError("the environment has no world before reset()")
        return self._world

    # ------------------------------------------------------------------ reset
    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._root = np.random.SeedSequence(seed)
        self.episode_seed = self._root.spawn(1)[0]
        # the second stream is reserved for stochastic HDV behaviour (SUMO's seed in the sumo
        # backend; unused by today's built-in drivers)
        spawn_ss, drivers_ss, noise_ss, ctrl_ss = self.episode_seed.spawn(4)
        cfg = self.cfg
        sp = self.scenario.spawn(
            cfg.scenario, self.layout, np.random.default_rng(spawn_ss), cfg.vehicle
        )
        world = build_world(cfg, self.layout, sp, drivers_ss)  # built-in drivers or SUMO
        self._world, self._loop = world, None  # the fused loop binds to each episode's world
        self.spawn = sp
        n_cav = len(self.possible_agents)
        self.planner = Planner(cfg.planner, cfg.vehicle.a_max, world.lane[world.cav_idx])
        self.perception.reset(np.random.default_rng(noise_ss), world)
        self.controller.reset(n_cav, int(ctrl_ss.generate_state(1)[0]))
        self.agents = list(self.possible_agents)
        self.done = np.zeros(n_cav, dtype=bool)
        self.arrived = np.zeros(n_cav, dtype=bool)
        self._is_hdv = (world.kind == HDV).astype(float)
        constants = view_constants(
            cfg.observation,
            world.cav_idx,
            self._is_hdv,
            sp.start_s,
            sp.dest_s,
            self.lanes,
            self._stop_s,
            self.layout.signal is not None,
            world.lane_width,
            cfg.vehicle.a_max,
            cfg.planner.lc_start_offset,
            cfg.planner.n_base,
        )
        self._view = EpisodeView(self.possible_agents, self.lanes, constants)
        self.steps = 0
        self._summary = EpisodeSummary(n_cav, cfg.env.gamma)
        self.percept = self.perception.perceive(world)
        self.last_results = []
        self._decide_noise()
        obs, errors = self._observe()
        return obs, {a: {"perception_error": errors[k]} for k, a in enumerate(self.agents)}

    # ------------------------------------------------------------------- step
    def step(self, actions: dict):
        """One decision period; ``actions`` holds a valid, unmasked action index for every agent
        in ``self.agents`` (checked: :mod:`safe_rmm.env.action_check`)."""
        chosen = check_actions(  # the policy's actions, checked against the masks
            actions,
            self.agents,
            self.possible_agents,
            self._masks if self.check_masks else None,
            self.action_names,
        )
        self._plan([chosen.get(agent, 0) for agent in self.possible_agents])  # z(x, a)
        law = self.controller.fast_law() if self.fused else None
        if law is not None and can_fuse(self.world):  # controller -> vehicle, every tick
            stats = self._ticks_fused(law)
        else:
            stats = self._ticks()
        self.steps += 1
        return self._finish_step(stats)

    def _plan(self, actions: list[int]) -> None:
        """The planner step z(x, a): every CAV's action sets its reference; a lane change
        re-targets its lane, which the vehicle follows and reports at once."""
        if plan_step(self.world, self.planner, actions) and self.perception.with_reports:
            self.percept = self.perception.relane(self.percept, self.world)

    def _ticks(self) -> TickStats:
        """The control ticks of one decision period (:func:`~safe_rmm.env.ticks.run_ticks`):
        what the CAVs know, the controller and the truth model, then perception."""
        run = run_ticks(self._parts, self.percept)
        self.percept = run.percept
        if run.results is not None:
            self.last_results = run.results
        return run.stats

    @property
    def _parts(self) -> LoopParts:
        return LoopParts(self.cfg, self.world, self.controller, self.planner, self.perception)

    def priority(self) -> np.ndarray | None:
        """(n,) intent levels of the CAV order in force (:mod:`safe_rmm.control.order`), None
        under ``paper``."""
        if not self.cfg.planner.coordinated:
            return None
        return ranks(self.world.n, self.world.cav_idx, self.planner.intent)

    def _ticks_fused(self, law: FastLaw) -> TickStats:
        """The fast path: the same ticks in one numba call (a fast law never falls back)."""
        env_cfg, loop = self.cfg.env, self._loop
        if loop is None or not loop.bound_to(self.world, self.planner, law):
            loop = self._loop = FusedLoop(self.world, self.planner, law)
        speed_sum, hits, u, times = loop.run(env_cfg.ticks_per_decision, env_cfg.control_period)
        self.perception.skip(times[:-1])  # the noise stream advances once per tick
        self.percept = self.perception.perceive(self.world)
        self._fast_u, self._results = u, None  # ControlResults are built only when asked for
        return TickStats(np.zeros(len(u)), speed_sum, hits)

    def _finish_step(self, stats: TickStats):
        """Observations from the last perceived state, rewards from the truth, then the done
        flags (:mod:`safe_rmm.env.step_dicts`); ``stats`` summarise the step's ticks."""
        cfg, world, last = self.cfg, self.world, self.progress
        self._decide_noise()
        obs, errors = self._observe()
        terms = step_terms(
            self.progress,
            last,
            self.done,
            self.arrived,
            stats.speed_sum,
            cfg.env.ticks_per_decision,
            self.lanes.speed_limit,
            world.lane,
            world.cav_idx,
            stats.hits,
            stats.fallback,
            self._weights,
        ).tolist()
        cav = CavStep(
            terms,
            errors,
            world.crashed[world.cav_idx].tolist(),
            self.arrived.tolist(),
            self.progress.tolist(),
            self.done.tolist(),
        )
        timeout = world.time >= cfg.scenario.episode_time - 1e-9
        out = step_dicts(self.possible_agents, cav, timeout, self._ctrl_info, self._summary)
        self._summary.end_step()
        self.done[:] = out.done
        self.agents = [a for a, d in zip(self.possible_agents, out.done, strict=True) if not d]
        if not self.agents:  # the episode's summary (safe_rmm.env.summary)
            summary = self._summary.summary(world, self.arrived)
            for info in out.infos.values():
                info["episode"] = dict(summary)
        return obs, out.rewards, out.terminations, out.truncations, out.infos

    # ---------------------------------------------------------------- helpers
    @property
    def truth(self) -> np.ndarray:
        """(n, 4) true (x, y, vx, vy) [m, m/s] of this instant."""
        return self.percept.truth

    @property
    def perceived(self) -> np.ndarray:
        """(n_cav, n, 4) (x, y, vx, vy) of every vehicle as each CAV perceives it now."""
        return self.percept.perceived

    @property
    def error(self) -> np.ndarray:
        """(n_cav, n, 4) this instant's perception error (own rows zero)."""
        return self.percept.error

    def _scene(self) -> Scene:
        """What the CAVs know now (:attr:`percept`), with the planner's references."""
        return scene_now(self._parts, self.percept)

    def _decide_noise(self) -> None:
        """At a decision: a noise model that chooses its error against the policy
        (``adv_policy``) does so from the observations that candidate errors would give; the
        percept then carries its choice (held over the decision period's ticks)."""
        live = (~self.done).astype(float)
        if self.noise.decide(self._candidate_view, live):
            self.percept = self.perception.perceive(self.world)

    def _candidate_view(
        self, error: np.ndarray, restrict: bool = True
    ) -> tuple[np.ndarray, np.ndarray]:
        """Features (n_cav, F) and masks (n_cav, A) of every CAV had it perceived this
        instant's truth + ``error`` (n_cav, n, 4) (``restrict`` False: the planner's masks,
        without the controller's); nothing in the environment changes."""
        percept = replace(self.percept, error=error, perceived=self.percept.truth[None] + error)
        got = views(self._parts, percept, self._view, self.done, restrict)
        return got.feats, np.asarray(got.masks)

    def _observe(self) -> tuple[dict, np.ndarray]:
        """The observations of the CAVs not done, from this instant's :attr:`percept` (sets
        ``progress``; :func:`~safe_rmm.env.observe.observe`); returns them and the perception
        errors (n_cav, n - 1, 4) of every CAV."""
        obs, errors, self.progress = observe(self._parts, self.percept, self._view, self.done)
        self._masks = {a: o["action_mask"] for a, o in obs.items()}
        return obs, errors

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
            return _FAST_INFO.copy()
        return self._results[k].as_info() if self._results else {}

    # ---------------------------------------------------------- state/render
    def state(self) -> np.ndarray:
        """Global state for a centralised critic, (n_vehicles * 9 + 1,) float32, true values
        (:func:`~safe_rmm.env.view.critic_state`)."""
        world, cfg = self.world, self.cfg
        return critic_state(
            world,
            self.truth,
            self._is_hdv,
            self.progress,
            cfg.observation.vel_scale,
            world.time / cfg.scenario.episode_time,
        )

    def episode_stats(self) -> dict:
        """Summary of the episode so far: collisions involving a CAV, whether there was one,
        and the share of CAVs that arrived uncrashed (the rollout's episode statistics)."""
        return outcome(self.world, self.arrived)

    def render(self):
        from safe_rmm.env.render import render_frame

        return render_frame(self)

    def close(self) -> None:
        close = getattr(self.world, "close", None)  # the SUMO backend ends its simulation
        if close is not None:
            close()
