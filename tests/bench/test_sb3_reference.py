"""The shared-policy view and actor of bench/sb3_reference.py: what SB3 trains on and is scored
with is what the project's learner sees, less the masks (played as documented)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
from sb3_reference import SB3Actor, SharedPolicyView, allowed  # noqa: E402
from slot_env import GO, WAIT, SlotEnv  # noqa: E402  (bench/sb3_reference puts tests/marl on the path)


def test_a_masked_action_is_played_as_the_lowest_allowed_one():
    assert allowed(2, np.array([0, 1, 1], np.int8)) == 2
    assert allowed(0, np.array([0, 0, 1], np.int8)) == 2


def test_the_view_keeps_every_agent_until_the_episode_ends():
    view = SharedPolicyView(SlotEnv(3), seed=0)
    obs, _ = view.reset()
    assert set(obs) == set(view.possible_agents)
    # agent_0 goes alone: it has passed, the others wait
    obs, rew, term, trunc, _ = view.step({"agent_0": GO, "agent_1": WAIT, "agent_2": WAIT})
    assert set(obs) == set(view.possible_agents) and not any(term.values())
    # a passed agent's GO is masked: played as WAIT (its lowest allowed action), no collision
    obs, rew, term, _, _ = view.step({"agent_0": GO, "agent_1": GO, "agent_2": WAIT})
    assert view.env.collisions == 0 and view.env.passed[1]
    obs, rew, term, _, _ = view.step({"agent_0": GO, "agent_1": GO, "agent_2": GO})
    assert all(term.values()) and not view.agents  # every agent ends at once
    assert view.env.passed.all()


def test_resets_without_a_seed_replay_the_same_training_episodes():
    a, b = SharedPolicyView(SlotEnv(3), seed=5), SharedPolicyView(SlotEnv(3), seed=5)
    first = [a.reset()[0]["agent_0"].copy() for _ in range(3)]
    second = [b.reset()[0]["agent_0"].copy() for _ in range(3)]
    assert all(np.array_equal(x, y) for x, y in zip(first, second, strict=True))
    assert not np.array_equal(first[0], first[1])  # a new episode each time


class _Summarised(SlotEnv):
    """The slot game with an episode summary in its infos, as the driving environment has."""

    def step(self, actions):
        obs, rew, term, trunc, infos = super().step(actions)
        return obs, rew, term, trunc, {a: {"episode": {"efficiency_return": 1.0}} for a in infos}


def test_sb3_never_sees_the_environments_episode_summary():
    """SB3 takes ``info["episode"]`` for its Monitor's record and reads ``["r"]`` from it."""
    view = SharedPolicyView(_Summarised(2), seed=0)
    view.reset()
    while view.agents:
        *_, infos = view.step(dict.fromkeys(view.agents, GO))
        assert infos and all("episode" not in info for info in infos.values())


class _Fixed:
    """A policy whose distribution is fixed: (0.5, 0.3, 0.2) for every observation."""

    def get_distribution(self, obs):
        probs = torch.tensor([[0.5, 0.3, 0.2]]).expand(len(obs), 3)
        return type("D", (), {"distribution": torch.distributions.Categorical(probs=probs)})()


def test_the_actor_moves_a_masked_actions_probability_where_it_is_played():
    mask = torch.tensor([[1, 1, 1], [0, 1, 1], [0, 0, 1]], dtype=torch.int8)
    probs = SB3Actor(_Fixed()).dist(torch.zeros(3, 4), mask).probs
    expected = torch.tensor([[0.5, 0.3, 0.2], [0.0, 0.8, 0.2], [0.0, 0.0, 1.0]])
    assert torch.allclose(probs, expected)
