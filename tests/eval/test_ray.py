"""Scale-out: evaluation episodes and training rollouts on a Ray head with 2 workers, started on
loopback like a one-node cluster, give exactly the local results for the same seeds."""

import os
import secrets
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from safe_rmm.env.observation import n_features
from safe_rmm.eval.envspec import EnvSpec
from safe_rmm.eval.policies import PolicySpec
from safe_rmm.eval.pool import run_tasks
from safe_rmm.marl.executors import make_executor
from safe_rmm.marl.networks import Actor
from safe_rmm.settings import load_config

ray = pytest.importorskip("ray")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def head(tmp_path_factory):
    """``ray start --head`` on 127.0.0.1 with 2 CPUs; yields its address, stops it after.

    Ray 2.61 enables token authentication by default: the cluster and this process share a
    random token in a temporary file (``RAY_AUTH_TOKEN_PATH``), never the user's
    ``~/.ray/auth_token``.
    """
    exe = Path(sys.executable).with_name("ray")
    ray_cli = str(exe) if exe.exists() else shutil.which("ray")
    port = _free_port()
    tmp = tmp_path_factory.mktemp("ray")
    saved = os.environ.get("RAY_AUTH_TOKEN_PATH")
    token = tmp / "auth_token"
    token.write_text(secrets.token_hex(32))
    token.chmod(0o600)
    os.environ["RAY_AUTH_TOKEN_PATH"] = str(token)
    env_args = [
        "--head",
        "--node-ip-address=127.0.0.1",
        f"--port={port}",
        "--num-cpus=2",
        "--include-dashboard=false",
        f"--temp-dir={tmp}",
        "--disable-usage-stats",
    ]
    for _ in range(2):  # a head stopped just before may still hold its ports
        got = subprocess.run(
            [ray_cli, "start", *env_args], capture_output=True, text=True, timeout=180
        )
        if got.returncode == 0:
            break
        subprocess.run([ray_cli, "stop", "--force"], capture_output=True, timeout=120)
    else:
        pytest.fail(f"ray start failed:\n{got.stdout[-2000:]}\n{got.stderr[-2000:]}")
    try:
        yield f"127.0.0.1:{port}"
    finally:
        ray.shutdown()
        subprocess.run([ray_cli, "stop", "--force"], capture_output=True, timeout=120)
        if saved is None:
            os.environ.pop("RAY_AUTH_TOKEN_PATH", None)
        else:
            os.environ["RAY_AUTH_TOKEN_PATH"] = saved


def _cfg():
    return load_config("intersection", sets=["scenario.episode_time=2"])


def test_evaluation_on_ray_equals_local(head):
    cfg = _cfg()
    tasks = [
        (EnvSpec(cfg, noise, "robust_mpc"), PolicySpec("scripted", "random"), s)
        for noise, s in (("rand", 3), ("rand", 4), ("err_t", 4))
    ]
    local = run_tasks(tasks, 1, progress=False)
    remote = run_tasks(tasks, 2, progress=False, ray_address=head)
    assert [r.to_dict() for r in remote] == [r.to_dict() for r in local]


def test_rollouts_on_ray_equal_local(head):
    cfg = _cfg()
    spec = EnvSpec(cfg, "none", "simple")
    shape = (n_features(cfg.observation), spec().n_actions, 16)
    weights = Actor(*shape).state_dict()
    out = []
    for address in (None, head):
        ex = make_executor(spec, shape, 2 if address else 1, address)
        try:
            out.append(ex.run(weights, [5, 6], 0.99))
        finally:
            ex.close()
    for a, b in zip(*out, strict=True):
        assert a.stats == b.stats
        for p, q in zip(a.trajectories, b.trajectories, strict=True):
            assert np.array_equal(p.obs, q.obs) and np.array_equal(p.act, q.act)
            assert np.array_equal(p.rew, q.rew)
