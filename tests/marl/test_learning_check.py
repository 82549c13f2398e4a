"""The learning check: the project's trainer learns the slot game (slot_env.py), a broken one
does not.

The trainer is the one that trains on the driving scenarios (``marl.generic.train`` ->
``TrainingRun`` -> rollouts, ``Learner.update``), plain MAPPO (Safe-MM's losses) with MAPPO's
standard settings (:data:`SETTINGS`). Its greedy policy, validated by the run itself on
``validate_episodes`` held-out episodes after :data:`UPDATES` updates, must score at least
95 % of the brute-force optimum of those episodes, for 3 training seeds. It starts in the
greedy trap (its initial bias on action 0, GO, makes everyone go: a negative score) and must
also beat the order trap (taking turns blind to the weights: 85 % with two agents).

Negative controls: the same check with the advantage's sign flipped (``train.advantage_sign
= -1``) or the actor's learning rate at 0 must fail.
"""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from slot_env import SlotEnv, SlotSpec

from safe_rmm.marl.config import TrainConfig
from safe_rmm.marl.generic import train
from safe_rmm.marl.run_seeds import validation_seeds

AGENTS = 2
UPDATES = 30  # 95 % was first reached after 12, 10 and 4 updates (seeds 0, 1, 2)
SETTINGS = {
    "lr_actor": 5e-4,
    "episodes_per_update": 16,
    "epochs": 15,
    "minibatches": 1,
    "entropy": 0.01,
}  # about 80 agent-steps per update
TARGET = 0.95
VALIDATION_EPISODES = 64


def _check(out, seed: int, **overrides) -> dict:
    """Train on the slot game of AGENTS agents; the final validation's share of the optimum and the
    logged diagnostics of the first and last update."""
    settings = {**SETTINGS, **overrides}
    episodes = UPDATES * settings["episodes_per_update"]
    cfg = TrainConfig(
        episodes=episodes,
        workers=1,
        validate_every=episodes,
        validate_episodes=VALIDATION_EPISODES,
        checkpoint_every=episodes,
        **settings,
    )
    train(SlotSpec(AGENTS), cfg, out, seed)
    env = SlotEnv(AGENTS)
    optimum = []
    for s in validation_seeds(seed, VALIDATION_EPISODES):
        env.reset(seed=s)
        optimum.append(env.optimum())
    with open(out / "validation.csv") as fh:
        rows = list(csv.DictReader(fh))
    log = [json.loads(x) for x in (out / "log.jsonl").read_text().splitlines()]
    share = [float(r["efficiency_return"]) / np.mean(optimum) for r in rows]
    per_update = log[:: settings["episodes_per_update"]]
    return {
        "initial": share[0],
        "final": share[-1],
        "first": log[0],
        "last": log[-1],
        "updates": per_update,
    }


_RUNS: dict = {}


@pytest.fixture(scope="module")
def check(tmp_path_factory):
    def run(seed: int, **overrides) -> dict:
        key = (seed, tuple(sorted(overrides.items())))
        if key not in _RUNS:
            _RUNS[key] = _check(tmp_path_factory.mktemp("slot"), seed, **overrides)
        return _RUNS[key]

    return run


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_trainer_reaches_95_percent_of_the_optimum(check, seed):
    res = check(seed)
    print(
        f"seed {seed}: {res['initial']:.3f} of the optimum before training, "
        f"{res['final']:.3f} after {UPDATES} updates"
    )
    assert res["initial"] < 0  # it starts in the greedy trap
    assert res["final"] >= TARGET


def test_the_diagnostics_show_the_critic_learning_and_the_policy_settling(check):
    first, last = check(0)["first"], check(0)["last"]
    assert last["explained_variance"] > 0.5 > first["explained_variance"]
    assert last["entropy"] < first["entropy"]
    assert last["act_share_0"] < first["act_share_0"]  # fewer agents rush for the slot
    for row in (first, last):
        assert 0 <= row["clip_frac"] <= 1 and row["kl_final"] >= 0


def test_every_update_logs_finite_diagnostics_and_the_critic_improves(check):
    updates = check(0)["updates"]
    assert len(updates) == UPDATES
    keys = (
        "explained_variance",
        "explained_variance_after",
        "approx_kl",
        "kl_final",
        "clip_frac",
        "entropy",
        "kl_to_init",
        "greedy_as_init",
        "adv_mean",
    )
    for row in updates:
        for key in keys:
            assert np.isfinite(row[key]), (row["episode"], key)
        for key in [k for k in row if k.startswith("adv_snr_")]:
            assert np.isfinite(row[key]), (row["episode"], key)
    ev = [row["explained_variance"] for row in updates]
    third = UPDATES // 3
    assert np.mean(ev[-third:]) > np.mean(ev[:third]) + 0.2  # the critic learns the game
    # it left the greedy trap (everyone on GO): its greedy choice differs at many states
    assert updates[-1]["greedy_as_init"] < 0.9 and updates[-1]["kl_to_init"] > 0.1


def test_a_flipped_advantage_fails_the_check(check):
    res = check(0, advantage_sign=-1)
    print(f"advantage sign -1: {res['final']:.3f} of the optimum")
    assert res["final"] < TARGET


def test_a_zero_learning_rate_fails_the_check(check):
    res = check(0, lr_actor=0.0)
    print(f"actor learning rate 0: {res['final']:.3f} of the optimum")
    assert res["final"] < TARGET
    assert res["final"] == pytest.approx(res["initial"])  # a frozen actor: the initial policy
