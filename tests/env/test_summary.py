"""The episode summary in the last step's infos (:mod:`safe_rmm.env.summary`)."""

from __future__ import annotations

import numpy as np
import pytest

import safe_rmm
from safe_rmm.env.summary import EpisodeSummary


def _old_accumulation(env, seed: int) -> tuple[dict, list[dict], int]:
    """Play a random-action episode and sum its statistics step by step, as the evaluation and
    the rollout did before the env reported them; also return every step's infos."""
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    gamma = env.cfg.env.gamma
    eff = dict.fromkeys(env.possible_agents, 0.0)
    disc, fallbacks, decisions, steps = 1.0, 0, 0, []
    while env.agents:
        act = {a: int(rng.choice(np.flatnonzero(obs[a]["action_mask"]))) for a in env.agents}
        obs, _, _, _, infos = env.step(act)
        for agent, info in infos.items():
            terms = info["reward_terms"]
            eff[agent] += disc * (terms["velocity"] + terms["destination"])
            fallbacks += bool(info.get("controller", {}).get("fallback", False))
            decisions += 1
        disc *= gamma
        steps.append(infos)
    world = env.world
    cav = set(world.cav_idx.tolist())
    events = [c for c in world.collisions if c.i in cav or c.j in cav]
    old = {
        "efficiency_return": float(np.mean(list(eff.values()))),
        "collisions": len(events),
        "collided": bool(events),
        "success": float(np.mean(env.arrived & ~world.crashed[world.cav_idx])),
        "fallback_rate": fallbacks / max(decisions, 1),
    }
    return old, steps, fallbacks


@pytest.mark.parametrize(
    ("scenario", "controller", "seed"), [("highway", "pid_shield", 3), ("intersection", "mpc", 7)]
)
def test_summary_equals_the_per_step_accumulation(scenario, controller, seed):
    env = safe_rmm.make_env(scenario, noise="err_v", controller=controller)
    old, steps, fallbacks = _old_accumulation(env, seed)
    last = steps[-1]
    assert last, "the episode's last step reports at least one agent"
    for info in last.values():
        assert info["episode"] == old  # bit for bit: the same sums in the same order
    assert all("episode" not in info for infos in steps[:-1] for info in infos.values())
    assert env.episode_stats() == {k: old[k] for k in ("collisions", "collided", "success")}
    # the check is not vacuous: the episode has a nonzero efficiency return, and at least one
    # of the two seeded episodes has a fallback or a collision (asserted per case below)
    assert old["efficiency_return"] != 0.0
    if scenario == "highway":
        assert old["collisions"] > 0 and fallbacks > 0


def test_summary_discounts_and_counts_by_hand():
    s = EpisodeSummary(2, gamma=0.5)
    s.add(0, {"velocity": 1.0, "destination": 0.0}, fallback=True)
    s.add(1, {"velocity": 2.0, "destination": 1.0}, fallback=False)
    s.end_step()
    s.add(0, {"velocity": 1.0, "destination": 4.0}, fallback=False)
    s.end_step()
    assert s.efficiency == [1.0 + 0.5 * 5.0, 3.0]
    assert s.fallbacks == 1 and s.decisions == 3
