"""The per-agent dicts of one step, by hand: who terminates, who is truncated, who is left out."""

from __future__ import annotations

import numpy as np

from safe_rmm.env.step_dicts import CavStep, step_dicts
from safe_rmm.env.summary import EpisodeSummary

AGENTS = ["cav_0", "cav_1", "cav_2", "cav_3"]
TERMS = [[1.0, 0.0, 0.0, 0.0], [0.5, 2.0, 0.0, -1.0], [0.25, 0.0, -5.0, 0.0], [9.0, 9.0, 9.0, 9.0]]


def _cav(done=(False, False, False, True)) -> CavStep:
    errors = np.arange(4 * 3 * 4, dtype=float).reshape(4, 3, 4)
    return CavStep(
        TERMS,
        errors,
        crashed=[False, False, True, False],
        arrived=[False, True, False, False],
        progress=[10.0, 20.0, 30.0, 40.0],
        done=list(done),
    )


def _info(k: int) -> dict:
    return {"fallback": k == 0, "status": f"s{k}"}


def test_terminations_truncations_and_the_done_are_left_out():
    summary = EpisodeSummary(4, 0.9)
    out = step_dicts(AGENTS, _cav(), False, _info, summary)
    assert set(out.rewards) == set(out.infos) == {"cav_0", "cav_1", "cav_2"}  # cav_3 was done
    assert out.rewards == {"cav_0": 1.0, "cav_1": 1.5, "cav_2": -4.75}
    assert out.terminations == {"cav_0": False, "cav_1": True, "cav_2": True}  # arrived, crashed
    assert out.truncations == {"cav_0": False, "cav_1": False, "cav_2": False}
    assert out.done == [False, True, True, True]
    info = out.infos["cav_2"]
    assert info["reward_terms"] == {
        "velocity": 0.25,
        "destination": 0.0,
        "collision": -5.0,
        "mpc": 0,
    }
    assert np.array_equal(info["perception_error"], _cav().errors[2])
    assert info["controller"] == _info(2)
    assert (info["crashed"], info["arrived"], info["progress"]) == (True, False, 30.0)
    # the summary took the three CAVs' efficiency terms and cav_0's fallback
    assert summary.decisions == 3 and summary.fallbacks == 1
    assert summary.efficiency == [1.0, 2.5, 0.25, 0.0]


def test_timeout_truncates_every_cav_still_driving():
    out = step_dicts(AGENTS, _cav(done=(False,) * 4), True, _info, EpisodeSummary(4, 0.9))
    assert out.truncations == {"cav_0": True, "cav_1": False, "cav_2": False, "cav_3": True}
    assert out.terminations == {"cav_0": False, "cav_1": True, "cav_2": True, "cav_3": False}
    assert out.done == [True] * 4


def test_the_input_done_flags_are_not_modified():
    cav = _cav(done=(False,) * 4)
    step_dicts(AGENTS, cav, True, _info, EpisodeSummary(4, 0.9))
    assert cav.done == [False] * 4
