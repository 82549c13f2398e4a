"""What the CAV environment (:class:`~safe_rmm.env.cav_env.CavEnv`) is made of and shows.

:class:`CavEnvBase` builds the parts of the environment once from its config sections (noise
model, controller, perception, layout, spaces, lane table, reward weights, seed root) and gives
read-only access to what an episode holds: the spaces, the true world, this instant's percept
(truth, perceived states, error), the controller's results of the last control tick (built on
demand after the fast path), the critic's global state, the episode's statistics and the
rendered frame. The episode itself, ``reset`` and ``step``, is :class:`~safe_rmm.env.cav_env.
CavEnv`.
"""

from __future__ import annotations

import functools

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from safe_rmm.control.base import Controller, ControlResult
from safe_rmm.control.fused import FusedLoop
from safe_rmm.control.lanes import lane_table
from safe_rmm.control.simple import LaneKeepingController
from safe_rmm.env.noise import make_noise
from safe_rmm.env.perception import Percept, Perception
from safe_rmm.env.reward import weights
from safe_rmm.env.sections import EnvSections
from safe_rmm.env.spaces import env_spaces
from safe_rmm.env.summary import outcome
from safe_rmm.env.view import critic_state
from safe_rmm.scenarios import SCENARIOS, Layout
from safe_rmm.sim.world import World

_FAST_INFO = ControlResult(np.zeros(2)).as_info()  # what a FastLaw reports


@functools.lru_cache(maxsize=16)
def _layout(scenario_cfg) -> Layout:
    return SCENARIOS[scenario_cfg.name].layout(scenario_cfg)


class CavEnvBase(ParallelEnv):
    """The parts and read-only views of :class:`~safe_rmm.env.cav_env.CavEnv` (its docstring
    lists the arguments); an episode (``reset``) sets the attributes declared here."""

    percept: Percept  # what the CAVs know this instant
    progress: np.ndarray  # (n_cav,) progress along each CAV's route
    arrived: np.ndarray  # (n_cav,) bool
    _is_hdv: np.ndarray  # (n,) 1.0 for an HDV

    metadata = {"name": "safe_rmm_v0", "render_modes": ["rgb_array"], "is_parallelizable": True}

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

    # ------------------------------------------------ percept and last results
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
