"""Seeded determinism (SPEC 3): same seed + same actions -> bit-identical episodes, across
processes (different hash seeds, fresh numba/state), and different seeds -> different episodes."""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import safe_rmm
from safe_rmm.control.simple import LaneKeepingController

SCENARIOS = ("intersection", "highway")

SCRIPT = textwrap.dedent('''
    """Roll out seeded episodes and print one sha256 per step (JSON)."""
    import hashlib
    import json
    import sys

    import numpy as np

    import safe_rmm


    def _feed(h, env, obs, rewards=None, terms=None, truncs=None, infos=None):
        for a in sorted(obs):
            h.update(a.encode())
            h.update(obs[a]["observation"].tobytes())
            h.update(obs[a]["action_mask"].tobytes())
        for a in sorted(rewards or {}):
            h.update(np.float64(rewards[a]).tobytes())
            h.update(bytes([terms[a], truncs[a]]))
            for name, value in sorted(infos[a]["reward_terms"].items()):
                h.update(name.encode() + np.float64(value).tobytes())
        for a in sorted(infos or {}):
            h.update(np.ascontiguousarray(infos[a]["perception_error"]).tobytes())
        h.update(np.ascontiguousarray(env.world.state).tobytes())
        h.update(env.state().tobytes())
        h.update(np.float64(env.world.time).tobytes())


    def rollout(scenario, seed, noise="rand", episodes=2):
        """Episodes from one constructor seed; actions drawn from the mask by a seeded rng."""
        env = safe_rmm.make_env(scenario, noise=noise, seed=seed)
        rng = np.random.default_rng([seed, 12345])
        out = []
        for _ in range(episodes):
            obs, infos = env.reset()
            h = hashlib.sha256()
            _feed(h, env, obs, infos=infos)
            digests = [h.hexdigest()]
            while env.agents:
                acts = {a: int(rng.choice(np.flatnonzero(obs[a]["action_mask"])))
                        for a in env.agents}
                obs, rew, term, trunc, infos = env.step(acts)
                h = hashlib.sha256()
                _feed(h, env, obs, rew, term, trunc, infos)
                digests.append(h.hexdigest())
            out.append(digests)
        return out


    if __name__ == "__main__":
        seed = int(sys.argv[1])
        print(json.dumps({s: rollout(s, seed) for s in sys.argv[2:]}))
''')


@pytest.fixture(scope="module")
def script(tmp_path_factory):
    path = tmp_path_factory.mktemp("determinism") / "rollout.py"
    path.write_text(SCRIPT)
    return path


@pytest.fixture(scope="module")
def rollout(script):
    spec = importlib.util.spec_from_file_location("rollout_helper", script)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.rollout


def _start(script, seed, hash_seed):
    env = {**os.environ, "PYTHONHASHSEED": str(hash_seed)}
    return subprocess.Popen(
        [sys.executable, str(script), str(seed), *SCENARIOS],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=script.parent,
    )


def _result(proc):
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    return json.loads(out.strip().splitlines()[-1])


def test_same_seed_is_bit_identical_across_processes(script, rollout):
    procs = [_start(script, 7, hash_seed=1), _start(script, 7, hash_seed=2)]  # in parallel
    a, b = (_result(p) for p in procs)
    for scenario in SCENARIOS:
        assert len(a[scenario]) == 2
        for ep_a, ep_b in zip(a[scenario], b[scenario], strict=True):
            assert len(ep_a) > 5, "episode too short to test anything"
            assert len(ep_a) == len(ep_b)
            for step, (x, y) in enumerate(zip(ep_a, ep_b, strict=True)):
                assert x == y, f"{scenario}: processes diverge at step {step}"
            assert len(set(ep_a)) == len(ep_a), "identical steps: the hash sees nothing"
        # the second episode of one seed is a new one
        assert a[scenario][0][0] != a[scenario][1][0]
        # and this process reproduces the subprocesses
        assert rollout(scenario, 7) == a[scenario]


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_different_seeds_differ(rollout, scenario):
    a = rollout(scenario, 7, episodes=1)[0]
    b = rollout(scenario, 8, episodes=1)[0]
    assert a[0] != b[0]
    assert not set(a) & set(b)


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_noise_stream_is_seeded(rollout, scenario):
    """With ``rand`` noise the observations depend on the noise stream: a rerun in the same
    process (fresh env, same seed) must reproduce it, and no noise must differ from it."""
    a = rollout(scenario, 9, episodes=1)[0]
    assert rollout(scenario, 9, episodes=1)[0] == a
    assert rollout(scenario, 9, noise="none", episodes=1)[0][0] != a[0]


class _NoFastLaw(LaneKeepingController):
    """The same lane keeping, without the fused fast path (the generic per-tick loop)."""

    def fast_law(self):
        return None


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_fused_and_generic_paths_agree(scenario):
    """The env's docstring: the fused decision loop gives the same numbers bit for bit."""
    fast = safe_rmm.make_env(scenario, noise="rand", seed=3, fused=True)
    slow = safe_rmm.make_env(scenario, noise="rand", seed=3, controller=_NoFastLaw(), fused=True)
    of, _ = fast.reset()
    os_, _ = slow.reset()
    rng = np.random.default_rng(3)
    while fast.agents:
        acts = {a: int(rng.choice(np.flatnonzero(of[a]["action_mask"]))) for a in fast.agents}
        of, rf, tf, _, inf_ = fast.step(acts)
        os_, rs, ts, _, ins = slow.step(acts)
        np.testing.assert_array_equal(fast.world.state, slow.world.state)
        assert rf == rs and tf == ts
        for a in of:
            np.testing.assert_array_equal(of[a]["observation"], os_[a]["observation"])
            np.testing.assert_array_equal(inf_[a]["perception_error"], ins[a]["perception_error"])
    assert not slow.agents
