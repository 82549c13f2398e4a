"""The paper's scenarios behind one small interface, in the ``SCENARIOS`` registry.

A scenario turns its validated config into a :class:`Layout` (road, signal) once, and samples a
:class:`~safe_rmm.scenarios.base.Spawn` per episode from a seeded generator.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from safe_rmm.scenarios import highway, intersection, intersection_dense, intersection_spawn
from safe_rmm.scenarios.base import Signal, Spawn
from safe_rmm.sim.dynamics import VehicleConfig
from safe_rmm.sim.road import Road

__all__ = ["SCENARIOS", "Layout", "Scenario", "Signal", "Spawn"]


@dataclass(frozen=True)
class Layout:
    """The static part of a scenario: its road, signal phase and lane index."""

    road: Road
    signal: Signal | None
    index: dict


class Scenario:
    """Interface: ``layout(cfg)`` once, then ``spawn(cfg, layout, rng, vehicle)`` per episode."""

    config_cls: type

    def layout(self, cfg) -> Layout:
        raise NotImplementedError

    def spawn(self, cfg, layout: Layout, rng: np.random.Generator, vehicle: VehicleConfig) -> Spawn:
        raise NotImplementedError


class Intersection(Scenario):
    config_cls = intersection.IntersectionConfig

    def layout(self, cfg) -> Layout:
        road, index = intersection.build_road(cfg)
        return Layout(road, intersection.signal(cfg, index), index)

    def spawn(self, cfg, layout, rng, vehicle):
        return intersection_spawn.spawn(
            cfg, layout.road, layout.index, rng, vehicle.length, vehicle.width, vehicle.a_max
        )


class IntersectionDense(Scenario):
    """The dense, unsignalised four-arm intersection (:mod:`~safe_rmm.scenarios.
    intersection_dense`)."""

    config_cls = intersection_dense.IntersectionDenseConfig

    def layout(self, cfg) -> Layout:
        road, index = intersection.build_road(cfg)
        return Layout(road, intersection_dense.signal(cfg, index), index)

    def spawn(self, cfg, layout, rng, vehicle):
        return intersection_dense.spawn(
            cfg, layout.road, layout.index, rng, vehicle.length, vehicle.width, vehicle.a_max
        )


class Highway(Scenario):
    config_cls = highway.HighwayConfig

    def layout(self, cfg) -> Layout:
        return Layout(highway.build_road(cfg), None, {})

    def spawn(self, cfg, layout, rng, vehicle):
        return highway.spawn(cfg, layout.road, rng, vehicle.length, vehicle.width)


SCENARIOS: dict[str, Scenario] = {
    "intersection": Intersection(),
    "highway": Highway(),
    "intersection_dense": IntersectionDense(),
}
