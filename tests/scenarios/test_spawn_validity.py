"""Spawn validity: the documented caps spawn, defaults never need the fallback, clipped
parameters are refused, and spawns outside the safe set are marked."""

from __future__ import annotations

import numpy as np
import pytest

from safe_rmm.config import ConfigError
from safe_rmm.scenarios import SCENARIOS, base
from safe_rmm.scenarios.base import SpawnError, check_headway
from safe_rmm.settings import load_config
from safe_rmm.sim.collision import overlap_matrix
from safe_rmm.sim.dynamics import VehicleConfig

VC = VehicleConfig()
CAPS = {"intersection": {"n_cavs": 8, "n_hdvs": 6}, "highway": {"n_cavs": 8, "n_hdvs": 10}}
SPAWN_MODULE = {"intersection": "intersection_spawn", "highway": "highway"}  # where spawn() is


def _caps_of(cls) -> dict:
    return {f: cls.model_fields[f].metadata for f in ("n_cavs", "n_hdvs")}


@pytest.mark.parametrize("name", sorted(CAPS))
def test_every_cap_spawns_for_50_seeds(name):
    scen = SCENARIOS[name]
    for field, meta in _caps_of(scen.config_cls).items():  # the caps are the fields' bounds
        assert CAPS[name][field] == next(m.le for m in meta if hasattr(m, "le"))
    cfg = scen.config_cls(**CAPS[name])
    layout = scen.layout(cfg)
    for seed in range(50):
        sp = scen.spawn(cfg, layout, np.random.default_rng(seed), VC)
        n = len(sp.state)
        assert n == cfg.n_cavs + cfg.n_hdvs
        assert not overlap_matrix(sp.state, np.full(n, VC.length), np.full(n, VC.width)).any()
    if name == "intersection":  # followers a headway behind on every shared approach
        approach = {lane: (arm, i) for (arm, i, _), lane in layout.index.items()}
        s = [layout.road.lanes[ln].to_frenet(sp.state[k, :2])[0] for k, ln in enumerate(sp.lane)]
        assert check_headway(
            [approach[int(ln)] for ln in sp.lane],
            [float(x) for x in s],
            list(sp.state[:, 3]),
            VC.length,
            cfg.spawn_margin,
            cfg.spawn_headway,
        )


@pytest.mark.parametrize("name", sorted(CAPS))
def test_defaults_never_use_the_fallback(name, monkeypatch):
    """The one-by-one fallback runs only where whole draws fail: the defaults draw the very
    episodes they drew before it existed."""
    calls = []
    real = base.place_one_by_one

    def spy(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    mod = __import__(f"safe_rmm.scenarios.{SPAWN_MODULE[name]}", fromlist=["x"])
    monkeypatch.setattr(mod, "place_one_by_one", spy)
    scen = SCENARIOS[name]
    cfg = scen.config_cls()
    layout = scen.layout(cfg)
    for seed in range(100):
        scen.spawn(cfg, layout, np.random.default_rng(seed), VC)
    assert not calls
    dense = scen.config_cls(**CAPS[name])
    scen.spawn(dense, scen.layout(dense), np.random.default_rng(0), VC)
    assert calls  # the negative control: the caps do need it


def test_impossible_spawn_is_a_spawn_error():
    cfg = SCENARIOS["highway"].config_cls(n_lanes=1, n_cavs=8, cav_spawn_range=(5.0, 6.0))
    with pytest.raises(SpawnError, match=r"scenario\.n_cavs"):
        SCENARIOS["highway"].spawn(
            cfg, SCENARIOS["highway"].layout(cfg), np.random.default_rng(0), VC
        )


@pytest.mark.parametrize(
    ("sets", "field"),
    [
        (["scenario.stop_go_decel=6.0"], "scenario.stop_go_decel"),
        (["scenario.stop_go_reaccel=4.5"], "scenario.stop_go_reaccel"),
        (["scenario.speed_limit=26", "vehicle.v_max=25"], "scenario.speed_limit"),
        (["drivers.idm_a_max=4.0"], "drivers.idm_a_max"),
    ],
)
def test_parameters_the_truth_model_would_clip_are_refused(sets, field):
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        load_config("highway", sets=sets)


def test_parameters_at_the_limits_are_accepted():
    cfg = load_config(
        "highway", sets=["scenario.stop_go_decel=5.886", "scenario.stop_go_reaccel=3.924"]
    )
    assert cfg.scenario.stop_go_decel == -cfg.vehicle.a_min
    # a harder stop-and-go is possible once the truth model allows it
    cfg = load_config("highway", sets=["scenario.stop_go_decel=7", "vehicle.a_min=-7"])
    assert cfg.scenario.stop_go_decel == 7.0
