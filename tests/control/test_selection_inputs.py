"""The per-config constants of the selection (:func:`~safe_rmm.control.selection_inputs.
constants`) are those of the config they are asked for, cached per config object."""

from __future__ import annotations

import numpy as np

from safe_rmm.control.barrier_config import BarrierConfig
from safe_rmm.control.selection_inputs import constants


def test_constants_are_the_configs_and_cached_per_object():
    cfg = BarrierConfig()
    c = constants(cfg)
    assert constants(cfg) is c  # cached
    assert np.array_equal(c.eps, np.asarray(cfg.epsilon, dtype=float))
    assert c.radius == float(np.hypot(cfg.epsilon[0], cfg.epsilon[1]))
    p = cfg.preceding
    assert c.contact == 0.5 * cfg.length * np.cos(p.ego_heading_max) + 0.5 * cfg.width
    assert c.cross[1:] == (
        cfg.zone_clear,
        cfg.cross_range,
        cfg.merge_accel,
        cfg.merge_lat_accel,
        cfg.box_corners,
        cfg.commit_spare,
    )
    assert c.body == (cfg.width, cfg.length, cfg.ahead_range, cfg.rear_range)
    other = cfg.model_copy(update={"epsilon": (0.0, 0.0, 0.0, 0.0), "cross_range": 30.0})
    o = constants(other)  # a copy with other values gets its own constants
    assert o is not c and o.radius == 0.0 and o.cross[2] == 30.0 and c.cross[2] == 80.0
    for _ in range(40):  # many copies (a non-robust controller's) keep the cache small
        constants(cfg.model_copy())
    assert constants(cfg).radius == c.radius
