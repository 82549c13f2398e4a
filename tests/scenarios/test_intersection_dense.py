"""The dense four-arm intersection: CAVs from every arm, non-yielding HDVs never behind a CAV
on the same approach lane, no signal phase, the registry and config entries."""

import numpy as np
import pytest

from safe_rmm.config import ConfigError
from safe_rmm.scenarios import SCENARIOS
from safe_rmm.scenarios.intersection_dense import IntersectionDenseConfig, hdv_behind_cav
from safe_rmm.settings import load_config
from safe_rmm.sim.drivers import RUNNER
from safe_rmm.sim.dynamics import VehicleConfig


def _spawns(cfg, n=30):
    scen = SCENARIOS["intersection_dense"]
    layout = scen.layout(cfg)
    return layout, [
        scen.spawn(cfg, layout, np.random.default_rng(s), VehicleConfig()) for s in range(n)
    ]


def test_cavs_come_from_every_arm_and_hdvs_never_follow_a_cav():
    cfg = IntersectionDenseConfig()
    layout, spawns = _spawns(cfg)
    approach = {lane: (arm, i) for (arm, i, _), lane in layout.index.items()}
    arms = set()
    for sp in spawns:
        assert (sp.kind == 0).sum() == cfg.n_cavs and 6 <= cfg.n_cavs <= 8
        assert (sp.behaviour == RUNNER).all()
        assert not hdv_behind_cav(layout.road, sp, approach, cfg.n_cavs)
        arms |= {approach[int(ln)][0] for ln in sp.lane[: cfg.n_cavs]}
    assert arms == {"S", "E", "N", "W"}
    assert layout.signal.red == () and len(layout.signal.green) == len(layout.road.lanes)


def test_the_negative_control_finds_hdvs_behind_cavs_without_the_redraw():
    from safe_rmm.scenarios import intersection_spawn

    cfg = IntersectionDenseConfig(n_hdvs=4)
    layout = SCENARIOS["intersection_dense"].layout(cfg)
    approach = {lane: (arm, i) for (arm, i, _), lane in layout.index.items()}
    raw = [
        intersection_spawn.spawn(
            cfg, layout.road, layout.index, np.random.default_rng(s), 4.5, 1.8, 3.924
        )
        for s in range(40)
    ]
    assert any(hdv_behind_cav(layout.road, sp, approach, cfg.n_cavs) for sp in raw)


def test_registry_and_config():
    cfg = load_config("intersection_dense", sets=["scenario.n_cavs=8"])
    assert cfg.scenario.name == "intersection_dense" and cfg.scenario.n_cavs == 8
    with pytest.raises(ConfigError, match="scenario"):
        load_config("intersection_dense", sets=["scenario.n_cavs=9"])
