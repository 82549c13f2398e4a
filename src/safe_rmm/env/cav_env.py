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

The parts of the environment, built once, and its read-only views (spaces, world, percept,
last results, critic state, rendering) are in :mod:`safe_rmm.env.env_base`.

Fast path (opt-in, ``CavEnv(..., fused=True)`` or ``make_env(..., fused=True)``): when the
controller offers a :class:`~safe_rmm.control.base.FastLaw` (only lane keeping, ``simple``, does)
and the HDVs need no Python (no MOBIL), all ticks of a decision period run in one numba call,
:func:`~safe_rmm.control.fused_kernel.run_decision`, built from the same kernels in the same order
(same numbers bit for bit, tests/env/test_fast_path.py; about 3x the decisions per second of lane
keeping, ``bench/sim.py --generic``).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from safe_rmm.control.base import FastLaw, Scene
from safe_rmm.control.closed_loop import plan_step
from safe_rmm.control.fused import FusedLoop, can_fuse
from safe_rmm.control.order import ranks
from safe_rmm.control.planner import Planner
from safe_rmm.env.action_check import check_actions
from safe_rmm.env.env_base import CavEnvBase
from safe_rmm.env.episode_world import build_world
from safe_rmm.env.observe import EpisodeView, observe, views
from safe_rmm.env.reward import step_terms
from safe_rmm.env.step_dicts import CavStep, step_dicts
from safe_rmm.env.summary import EpisodeSummary
from safe_rmm.env.ticks import LoopParts, TickStats, run_ticks, scene_now
from safe_rmm.env.view import view_constants
from safe_rmm.sim.world import HDV


class CavEnv(CavEnvBase):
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

    check_masks = True  # step refuses masked actions (False: a test sends one on purpose)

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
