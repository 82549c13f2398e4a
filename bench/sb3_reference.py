"""A reference learner beside the project's MAPPO on the same work and budget: Stable-Baselines3's
PPO with one policy shared by every agent, through SuperSuit's vector wrapper.

    .venv/bin/python bench/sb3_reference.py --work slot --seeds 0 1 2 --json results/bench/sb3.json
    .venv/bin/python bench/sb3_reference.py --work highway --episodes 200 --seeds 0

Both learners get the same number of episodes (hence the same agent-steps, up to the episodes'
lengths), the same PPO settings (the project's :class:`TrainConfig`: learning rate, epochs,
minibatches, clip, GAE lambda, entropy, gamma, episodes per update) and the same network width.
They differ where the implementations do: SB3's shared policy sees each agent's observation only
(no centralised critic, no action masks, no initial bias towards action 0), the project's
MAPPO has the global-state critic and the masks. Both are then played greedily on the same
held-out episodes with the same episode loop (:func:`safe_rmm.marl.rollout.play_episode`) and
scored with the same figure: the slot game's share of its brute-force optimum, or the driving
scenario's discounted efficiency return (the paired difference's mean with its 95 % bootstrap
interval).

The work:
* ``slot``: the learning check's game (``tests/marl/slot_env.py``: who goes first through a
  shared slot), with the learning check's settings.
* ``highway`` / ``intersection``: the driving scenario with Safe-MM's training settings (plain
  MAPPO over the robust MPC-CBF), noise ``none``.

SB3 cannot mask actions: the view it trains on (:class:`SharedPolicyView`) plays a masked choice
as the lowest-index allowed action, and its greedy evaluation moves a masked action's
probability to the same action, so what is scored is what it played in training. Agents that
finish early see zero observations and reward 0 until the episode ends (SuperSuit's "black
death" semantics). SuperSuit 3.11's own ``black_death_v3`` ends an episode only when every agent
is both terminated *and* truncated, which an episode of terminating agents never is, so the
view does the same job itself and hands the result to ``pettingzoo_env_to_vec_env_v1``.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from gymnasium import spaces
from pettingzoo import ParallelEnv

from safe_rmm.eval.stats import bootstrap_mean_ci
from safe_rmm.marl.config import TrainConfig
from safe_rmm.marl.generic import train
from safe_rmm.marl.rollout import play_episode
from safe_rmm.marl.run_seeds import training_seed, validation_seeds
from safe_rmm.provenance import versions

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "marl"))  # the learning check's slot game
from slot_env import SlotSpec  # noqa: E402

# the learning check's settings (tests/marl/test_learning_check.py) on the slot game
SLOT_SETTINGS = {
    "lr_actor": 5e-4,
    "episodes_per_update": 16,
    "epochs": 15,
    "minibatches": 1,
    "entropy": 0.01,
}


# ------------------------------------------------------------------ the shared-policy view
class SharedPolicyView(ParallelEnv):
    """``env`` as a learner without masks and with a fixed set of agents sees it.

    Observations are the ``"observation"`` vectors (F,) float32; a masked action is played as
    the lowest-index allowed one (:func:`allowed`); agents that have finished get zeros and
    reward 0 until the last one finishes, when every agent terminates at once. A reset without
    a seed plays the next training episode of ``seed`` (:func:`training_seed`, the episodes the
    project's trainer plays with that seed).
    """

    metadata = {"name": "shared_policy_view", "render_modes": []}

    def __init__(self, env, seed: int) -> None:
        self.env, self.seed, self.episode = env, seed, 0
        self.possible_agents = list(env.possible_agents)
        self.agents: list[str] = []
        first = env.observation_space(self.possible_agents[0])
        self._space = first["observation"]
        self._zero = np.zeros(self._space.shape, np.float32)
        self._masks: dict[str, np.ndarray] = {}
        self.render_mode = None

    def observation_space(self, agent: str) -> spaces.Space:
        return self._space

    def action_space(self, agent: str) -> spaces.Space:
        return self.env.action_space(agent)

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is None:
            seed, self.episode = training_seed(self.seed, self.episode), self.episode + 1
        obs, infos = self.env.reset(seed=seed, options=options)
        self.agents = list(self.possible_agents)
        return self._view(obs), {a: _for_sb3(infos.get(a, {})) for a in self.agents}

    def step(self, actions: dict):
        live = list(self.env.agents)
        chosen = {a: allowed(int(actions[a]), self._masks[a]) for a in live}
        obs, rew, _, _, infos = self.env.step(chosen)
        done = not self.env.agents
        agents = list(self.agents)
        if done:
            self.agents = []
        return (
            self._view(obs),
            {a: float(rew.get(a, 0.0)) for a in agents},
            dict.fromkeys(agents, done),
            dict.fromkeys(agents, False),
            {a: _for_sb3(infos.get(a, {})) for a in agents},
        )

    def _view(self, obs: dict) -> dict:
        self._masks = {a: o["action_mask"] for a, o in obs.items()}
        return {
            a: obs[a]["observation"] if a in obs and a in self.env.agents else self._zero
            for a in self.possible_agents
        }


def allowed(action: int, mask: np.ndarray) -> int:
    """``action`` if ``mask`` (A,) allows it, else the lowest-index allowed action."""
    return action if mask[action] else int(np.flatnonzero(mask)[0])


class SB3Actor:
    """SB3's policy as the actor that :func:`play_episode` plays: each agent's action
    distribution, with a masked action's probability moved to :func:`allowed`'s choice."""

    def __init__(self, policy) -> None:
        self.policy = policy

    def dist(self, obs: torch.Tensor, mask: torch.Tensor) -> torch.distributions.Categorical:
        with torch.no_grad():
            probs = self.policy.get_distribution(obs).distribution.probs  # (n, A)
        moved = probs * mask
        first = mask.to(torch.float32).argmax(1)  # the lowest allowed action
        moved[torch.arange(len(first)), first] += (probs * (1 - mask)).sum(1)
        return torch.distributions.Categorical(probs=moved)


# ---------------------------------------------------------------------------- the work
@dataclass(frozen=True)
class Work:
    """A training task: the env factory, the trainer's settings, the evaluation score."""

    name: str
    env_fn: object
    cfg: TrainConfig
    gamma: float

    def score(self, stats: dict) -> float:
        """The figure both learners are compared on, from an episode's statistics."""
        if self.name == "slot":
            return stats["score"] / stats["optimum"]
        return stats["efficiency_return"]


def make_work(name: str, episodes: int | None, validate: int, agents: int = 2) -> Work:
    """The work ``name`` with ``episodes`` training episodes (None: its default budget);
    ``agents``: the slot game's players (2 to 4)."""
    if name == "slot":
        per = SLOT_SETTINGS["episodes_per_update"]
        n = episodes or 30 * per
        cfg = TrainConfig(
            episodes=n, workers=1, validate_every=n, validate_episodes=validate, checkpoint_every=n
        )
        return Work(name, SlotSpec(agents), cfg.model_copy(update=SLOT_SETTINGS), 0.99)
    from safe_rmm.eval.envspec import EnvSpec
    from safe_rmm.eval.training import method_config

    base = method_config("safe_mm", name)
    n = episodes or base.train.episodes
    cfg = base.train.model_copy(
        update={
            "episodes": n,
            "workers": 1,
            "validate_every": n,
            "validate_episodes": validate,
            "checkpoint_every": n,
            "episodes_per_update": min(base.train.episodes_per_update, n),
        }
    )
    return Work(name, EnvSpec(base, "none", "robust_mpc"), cfg, base.env.gamma)


# ------------------------------------------------------------------------- the learners
def train_mappo(work: Work, seed: int, out: Path, overrides: dict):
    """The project's MAPPO (``overrides``: TrainConfig fields of its own, e.g. an ablation);
    its final actor (not the best validated one, as SB3 keeps none)."""
    cfg = TrainConfig.model_validate({**work.cfg.model_dump(), **overrides})
    return train(work.env_fn, cfg, out, seed, gamma=work.gamma).learner.actor


def train_sb3(work: Work, seed: int, steps_per_episode: float):
    """SB3's PPO with one shared policy over every agent, on the same budget and settings."""
    import supersuit as ss
    from stable_baselines3 import PPO
    from stable_baselines3.common.utils import set_random_seed

    env = work.env_fn()
    n_agents = len(env.possible_agents)
    vec = ss.pettingzoo_env_to_vec_env_v1(SharedPolicyView(env, seed))
    vec = ss.concat_vec_envs_v1(vec, 1, num_cpus=0, base_class="stable_baselines3")
    c = work.cfg
    n_steps = max(2, round(c.episodes_per_update * steps_per_episode))  # per agent
    set_random_seed(seed)  # PPO(seed=...) would call the vector env's seed(), which
    # SuperSuit 3.11's wrapper forwards to an object without one
    model = PPO(
        "MlpPolicy",
        vec,
        learning_rate=c.lr_actor,
        n_steps=n_steps,
        batch_size=max(1, n_steps * n_agents // c.minibatches),
        n_epochs=c.epochs,
        gamma=work.gamma,
        gae_lambda=c.lam,
        clip_range=c.clip,
        ent_coef=c.entropy,
        max_grad_norm=c.max_grad_norm,
        policy_kwargs={"net_arch": [c.hidden, c.hidden]},
        device="cpu",
        verbose=0,
    )
    model.learn(total_timesteps=round(c.episodes * steps_per_episode) * n_agents)
    return SB3Actor(model.policy)


def evaluate(work: Work, actor, seeds: list[int]) -> list[float]:
    """Greedy scores of ``actor`` on the episodes of ``seeds``."""
    env = work.env_fn()
    return [work.score(play_episode(env, actor, s, work.gamma, greedy=True).stats) for s in seeds]


def _for_sb3(info: dict) -> dict:
    """An agent's info without ``"episode"``: SB3 reads that key as its Monitor's episode
    record (``{"r", "l", "t"}``), and the environment's own episode summary
    (:mod:`safe_rmm.env.summary`) under it would end training at the first log."""
    return {k: v for k, v in info.items() if k != "episode"}


def steps_per_episode(work: Work, seeds: list[int]) -> float:
    """Mean decisions per agent of an episode (under the uniform policy), to match budgets."""
    env, rng, steps = work.env_fn(), np.random.default_rng(0), []
    for s in seeds:
        obs, _ = env.reset(seed=s)
        t = 0
        while env.agents:
            acts = {a: int(rng.choice(np.flatnonzero(obs[a]["action_mask"]))) for a in env.agents}
            obs, *_ = env.step(acts)
            t += 1
        steps.append(t)
    return float(np.mean(steps))


def compare(work: Work, seed: int, eval_episodes: int, overrides: dict) -> dict:
    """Train both learners with ``seed`` and score them on the same held-out episodes."""
    seeds = validation_seeds(seed + 10_000, eval_episodes)  # unseen by either learner
    spe = steps_per_episode(work, seeds[:4])
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        mappo = evaluate(work, train_mappo(work, seed, Path(tmp) / "mappo", overrides), seeds)
        t1 = time.perf_counter()
        sb3 = evaluate(work, train_sb3(work, seed, spe), seeds)
        t2 = time.perf_counter()
    diff = np.subtract(mappo, sb3)
    lo, hi = bootstrap_mean_ci(diff)
    return {
        "seed": seed,
        "episodes": work.cfg.episodes,
        "steps_per_episode": spe,
        "mappo": float(np.mean(mappo)),
        "sb3": float(np.mean(sb3)),
        "mappo_minus_sb3": {"mean": float(diff.mean()), "lo": lo, "hi": hi},
        "seconds": {"mappo": t1 - t0, "sb3": t2 - t1},
    }


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--work", choices=("slot", "highway", "intersection"), default="slot")
    p.add_argument("--episodes", type=int, help="training episodes (default: the work's)")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--eval-episodes", type=int, default=64)
    p.add_argument("--agents", type=int, default=2, help="players of the slot game (2 to 4)")
    p.add_argument("--json", type=Path)
    p.add_argument(
        "--mappo-set",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="a TrainConfig field for the project's MAPPO only (e.g. keep_max_bias=0)",
    )
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    work = make_work(args.work, args.episodes, min(args.eval_episodes, 20), args.agents)
    overrides = dict(kv.split("=", 1) for kv in args.mappo_set)
    rows = [compare(work, s, args.eval_episodes, overrides) for s in args.seeds]
    unit = "share of optimum" if work.name == "slot" else "efficiency return"
    print(
        f"{work.name}: {work.cfg.episodes} training episodes, greedy {unit} on "
        f"{args.eval_episodes} unseen episodes"
    )
    print(f"{'seed':>5} {'MAPPO':>8} {'SB3 PPO':>8}  MAPPO - SB3 [95 % CI]")
    for r in rows:
        d = r["mappo_minus_sb3"]
        print(
            f"{r['seed']:>5} {r['mappo']:>8.3f} {r['sb3']:>8.3f}  "
            f"{d['mean']:+.3f} [{d['lo']:+.3f}, {d['hi']:+.3f}]"
        )
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        record = {
            "work": work.name,
            "rows": rows,
            "versions": versions(),
            "machine": platform.platform(),
            "train": work.cfg.model_dump(mode="json"),
            "mappo_overrides": overrides,
        }
        args.json.write_text(json.dumps(record, indent=1))
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
