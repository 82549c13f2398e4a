"""The independent referee: exported episodes re-checked by CommonRoad's drivability checker
and by shapely at every substep; their collision onsets (pairs, times) must be the project's.

Needs the ``test`` extra's shapely and CommonRoad's checker (``make venv`` installs it without
its dependencies: commonroad-io pins a protobuf that the pinned tensorboard cannot use, and the
checker's geometry core needs only numpy)."""

from __future__ import annotations

import numpy as np
import pytest

from safe_rmm.eval.envspec import EnvSpec
from safe_rmm.eval.episode import run_episode
from safe_rmm.eval.export import FORMAT, read_trajectory, write_trajectory
from safe_rmm.eval.policies import PolicySpec
from safe_rmm.eval.runner import evaluate
from safe_rmm.settings import load_config

from .checker import BACKENDS, onsets, recorded_onsets

pytest.importorskip("shapely")
pytest.importorskip("commonroad_dc.pycrcc")

KLM = PolicySpec("scripted", "keep_lane_max")


def _same(a, b, tol=1e-6) -> bool:
    return len(a) == len(b) and all(
        x[:2] == y[:2] and abs(x[2] - y[2]) < tol for x, y in zip(a, b, strict=True)
    )


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """Episodes of the non-robust PID controller at the intersection under ``rand``: some
    collide, some do not."""
    out = tmp_path_factory.mktemp("traj")
    cfg = load_config("intersection", sets=["scenario.episode_time=6.0"])
    cell = evaluate(
        cfg, ["rand"], KLM, "pid", 6, 0, {"policy": "klm"}, progress=False, export=str(out)
    )[0]
    files = sorted(out.glob("*.npz"))
    return cell, [read_trajectory(f) for f in files]


def test_export_format(exported):
    cell, trajs = exported
    assert len(trajs) == cell["episodes"] == 6
    for tr in trajs:
        t, n = tr["pose"].shape[:2]
        assert tr["pose"].shape == (t, n, 4) and tr["time"].shape == (t,)
        assert tr["time"][0] == 0.0 and np.allclose(np.diff(tr["time"]), 0.01)
        assert tr["length"].shape == tr["width"].shape == tr["kind"].shape == (n,)
        assert tr["meta"]["format"] == FORMAT and tr["meta"]["controller"] == "pid"
        assert tr["meta"]["seed"] in cell["episode_seeds"]
        # the last frame is the end of the episode
        rec = next(r for r in cell["records"] if r["seed"] == tr["meta"]["seed"])
        assert tr["time"][-1] == pytest.approx(rec["sim_time"])


@pytest.mark.parametrize("backend", sorted(BACKENDS))
def test_referee_agrees_on_every_onset(exported, backend):
    _, trajs = exported
    colliding = [tr for tr in trajs if len(tr["collisions"])]
    clean = [tr for tr in trajs if not len(tr["collisions"])]
    assert colliding and clean  # both kinds of episode are checked
    for tr in trajs:
        got, own = onsets(tr, backend), recorded_onsets(tr)
        assert _same(got, own), (tr["meta"]["seed"], got, own)


@pytest.mark.parametrize("backend", sorted(BACKENDS))
def test_referee_sees_a_contact_the_file_does_not_record(exported, backend):
    """Negative control: a collision-free episode with one vehicle moved onto another from
    frame 50 on is flagged at exactly that frame."""
    _, trajs = exported
    tr = dict(next(tr for tr in trajs if not len(tr["collisions"])))
    pose = tr["pose"].copy()
    pose[50:, 1, :3] = pose[50:, 0, :3] + [1.0, 0.5, 0.1]
    tr["pose"] = pose
    assert onsets(tr, backend)[:1] == [(0, 1, pytest.approx(tr["time"][50]))]
    assert not _same(onsets(tr, backend), recorded_onsets(tr))


def test_export_does_not_change_the_episode(tmp_path):
    """Tracing runs the substeps one at a time (and not the fused fast path): same record."""
    cfg = load_config("intersection", sets=["scenario.episode_time=5.0"])
    env = EnvSpec(cfg, "rand", "simple")()
    env.fused = True  # opt in: the plain episode takes the fused fast path
    probe = lambda e: float(e.world.state[:, :4].sum())  # noqa: E731  (the whole state)
    plain = run_episode(env, KLM(env), 11, barrier_probe=probe, spawn_probe=probe).to_dict()
    traced = run_episode(env, KLM(env), 11, barrier_probe=probe, spawn_probe=probe, trace=True)
    assert traced.to_dict() == plain and env.fused
    path = write_trajectory(env, tmp_path / "e.npz", {"seed": 11})
    tr = read_trajectory(path)
    assert np.array_equal(tr["pose"][-1], env.world.state[:, :4])
    assert _same(onsets(tr, "shapely"), recorded_onsets(tr))
