"""The synthetic slot game of the learning check: the PettingZoo API, its optimum and its traps."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test
from slot_env import SlotEnv, SlotSpec, all_go, by_index, by_weight, play

from safe_rmm.marl.generic import env_dims

HERE = Path(__file__).resolve().parent


@pytest.mark.parametrize("n", [2, 3, 4])
def test_parallel_api(n):
    parallel_api_test(SlotEnv(n), num_cycles=50)
    assert env_dims(SlotEnv(n)) == (2 * n + 1, 2 * n + 1, 2)


@pytest.mark.parametrize("n", [2, 3, 4])
def test_the_optimum_the_order_trap_and_the_greedy_trap(n):
    env = SlotEnv(n)
    runs = {
        p.__name__: np.array([play(env, p, s) for s in range(100)])
        for p in (by_weight, by_index, all_go)
    }
    score = {k: v[:, 0].mean() / v[:, 1].mean() for k, v in runs.items()}
    # by weight, from the observations alone, is the brute-force optimum in every episode
    np.testing.assert_allclose(runs["by_weight"][:, 0], runs["by_weight"][:, 1], rtol=1e-12)
    assert score["by_index"] < 0.86  # taking turns blind to the weights fails a 95 % check
    assert score["all_go"] < 0  # everyone greedy: a collision every step
    np.testing.assert_allclose(runs["all_go"][:, 0], -0.5 * sum(0.99**t for t in range(n + 1)))


def test_a_passed_agent_may_only_wait_and_the_episode_ends_when_all_passed():
    env = SlotEnv(3)
    obs, _ = env.reset(seed=4)
    heaviest = int(np.argmax(env.w))
    obs, rew, term, trunc, _ = env.step(
        {a: int(i != heaviest) for i, a in enumerate(env.possible_agents)}
    )
    assert rew["agent_0"] == pytest.approx(env.w[heaviest]) and not any(term.values())
    assert obs[f"agent_{heaviest}"]["action_mask"].tolist() == [0, 1]
    for _ in range(2):
        obs, rew, term, trunc, _ = env.step(by_weight(obs))
    assert all(term.values()) and not any(trunc.values()) and env.agents == []
    assert env.episode_stats()["success"] == 1.0 and env.episode_stats()["collisions"] == 0


DRIVING = (
    "safe_rmm.sim",
    "safe_rmm.scenarios",
    "safe_rmm.control",
    "safe_rmm.env",
    "safe_rmm.eval",
    "safe_rmm.baselines",
    "safe_rmm.sumo",
    "safe_rmm.settings",
    "safe_rmm.methods",
)

_PROBE = """
import sys, tempfile
from slot_env import SlotSpec
from safe_rmm.marl.config import TrainConfig
from safe_rmm.marl.generic import train
with tempfile.TemporaryDirectory() as out:
    run = train(SlotSpec(3), TrainConfig(episodes=4, episodes_per_update=2, workers=1,
                validate_every=2, validate_episodes=2, checkpoint_every=2), out, 0)
    assert run.episode == 4
print(" ".join(sorted(m for m in sys.modules if m.startswith("safe_rmm"))))
"""


def test_marl_trains_the_toy_without_importing_driving_code():
    """A fresh interpreter trains two updates of the slot game through ``marl.generic`` (the
    run folder, validations and checkpoints included) and never loads a driving module."""
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")]),
    }
    done = subprocess.run(
        [sys.executable, "-c", _PROBE],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    loaded = done.stdout.split()
    assert "safe_rmm.marl.trainer" in loaded and "safe_rmm.marl.run" in loaded
    assert not [m for m in loaded if m.startswith(DRIVING)], loaded


def test_the_spec_rebuilds_the_same_game():
    a, b = SlotSpec(4)(), SlotSpec(4)()
    a.reset(seed=7), b.reset(seed=7)
    np.testing.assert_array_equal(a.state(), b.state())
