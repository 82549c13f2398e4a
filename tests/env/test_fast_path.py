"""The fused fast path (FastLaw -> control.fused_kernel.run_decision) against the generic path
(Controller.control + World.step per tick): same trajectories, observations, rewards and infos,
bit for bit, for every scenario and noise model, with random masked actions (lane changes too)."""

from __future__ import annotations

import numpy as np
import pytest

import safe_rmm
from safe_rmm.control.simple import LaneKeepingController

SCENARIOS = ("intersection", "highway")
MODELS = ("none", "rand", "err_t", "err_v")


def _count_fused(env) -> list[int]:
    """Count the decision steps that really took the fused path (``env._ticks_fused``)."""
    count, inner = [0], env._ticks_fused

    def counted(law):
        count[0] += 1
        return inner(law)

    env._ticks_fused = counted
    return count


def _rollout(
    scenario: str,
    noise: str,
    fused: bool,
    episodes: int = 3,
    expect_fused: bool | None = None,
    **kw,
) -> list:
    """Trajectories of ``episodes`` episodes; asserts that every decision step took the fused
    path, or none did (``expect_fused``, by default ``fused``)."""
    env = safe_rmm.make_env(scenario, noise=noise, seed=11, **kw)
    env.fused = fused
    fused_steps, steps = _count_fused(env), 0
    rng = np.random.default_rng(5)
    out = []
    for _ in range(episodes):
        obs, infos = env.reset()
        out.append((obs, infos))
        while env.agents:
            acts = {a: int(rng.choice(np.flatnonzero(obs[a]["action_mask"]))) for a in env.agents}
            obs, rew, term, trunc, infos = env.step(acts)
            steps += 1
            out.append(
                (
                    obs,
                    rew,
                    term,
                    trunc,
                    infos,
                    env.world.state.copy(),
                    env.state(),
                    env.world.s.copy(),
                    env.world.leader.copy(),
                    env.world.time,
                    [(c.i, c.j, c.time, c.rel_speed) for c in env.world.collisions],
                    [r.u.tolist() for r in env.last_results],
                )
            )
    want = fused if expect_fused is None else expect_fused
    assert steps > 0 and fused_steps[0] == (steps if want else 0), (fused_steps[0], steps)
    return out


def _same(a, b, path="") -> None:
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), path
        for k in a:
            _same(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, (list, tuple)):
        assert type(a) is type(b) and len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _same(x, y, f"{path}[{i}]")
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape, path
        assert a.tobytes() == b.tobytes(), path
    else:
        assert type(a) is type(b) and a == b, (path, a, b)


@pytest.mark.parametrize("noise", MODELS)
@pytest.mark.parametrize("scenario", SCENARIOS)
def test_fused_equals_generic(scenario, noise):
    _same(_rollout(scenario, noise, True), _rollout(scenario, noise, False))


def test_fused_path_is_used_and_can_be_refused():
    assert LaneKeepingController().fast_law() is not None

    class Custom(LaneKeepingController):  # overriding control() must disable the fast path
        def control(self, scene):
            return super().control(scene)

    assert Custom().fast_law() is None

    class Declared(LaneKeepingController):  # ... unless it declares the law unchanged
        fusable = True

        def control(self, scene):
            return super().control(scene)

    assert Declared().fast_law() is not None


def test_mobil_falls_back_to_the_generic_path():
    # MOBIL runs in Python between ticks, so the fused loop must not be used; results still agree
    _same(
        _rollout("highway", "rand", True, expect_fused=False, drivers={"mobil": True}),
        _rollout("highway", "rand", False, drivers={"mobil": True}),
    )


def test_fused_equals_generic_when_lane_changes_are_aborted():
    # a 0.4 s time-out ends most changes before the CAV has left its lane, so they are aborted
    # (27 aborts in these episodes; the lane is given back mid-period): both paths must do it
    # at the same tick, with the same geometry after it
    kw = {"planner": {"lc_timeout": 0.4}}
    _same(_rollout("highway", "none", True, **kw), _rollout("highway", "none", False, **kw))
