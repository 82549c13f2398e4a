"""SUMO networks from our road description: geometry, signal program, routes and the cache."""

from __future__ import annotations

import numpy as np
import pytest
import sumolib

from safe_rmm.scenarios import SCENARIOS
from safe_rmm.settings import load_config
from safe_rmm.sumo.network import build_network


def _dist_to_polyline(p: np.ndarray, pts: np.ndarray) -> float:
    a, b = pts[:-1], pts[1:]
    ab = b - a
    t = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.einsum("ij,ij->i", ab, ab), 0.0, 1.0)
    return float(np.min(np.linalg.norm(a + t[:, None] * ab - p, axis=1)))


def _route_shapes(net, route) -> list[np.ndarray]:
    """Shapes of the SUMO lanes a vehicle on ``route`` drives: first lane, the junction's
    internal lanes (a left turn has two: it may wait half-way), exit lane."""
    first = net.getLane(f"{route.edges[0]}_{route.lane_index}")
    shapes = [np.array(first.getShape())]
    if len(route.edges) == 1:
        return shapes
    (con,) = [c for c in first.getOutgoing() if c.getToLane().getEdge().getID() == route.edges[1]]
    via = con.getViaLaneID()
    while via:
        lane = net.getLane(via)
        shapes.append(np.array(lane.getShape()))
        (nxt,) = lane.getOutgoing()
        via = nxt.getViaLaneID()
    return shapes + [np.array(con.getToLane().getShape())]


def _setup(tmp_path, scenario: str, **sets):
    cfg = load_config(scenario, sets=[f"{k}={v}" for k, v in sets.items()])
    layout = SCENARIOS[scenario].layout(cfg.scenario)
    build_network.cache_clear()
    net = build_network(cfg.scenario, cfg.env.sumo.exit_extension, str(tmp_path))
    return (
        cfg,
        layout,
        net,
        sumolib.net.readNet(str(net.net_file), withInternal=True, withPrograms=True),
    )


@pytest.mark.parametrize(
    "scenario,sets",
    [
        ("highway", {}),
        ("highway", {"scenario.n_lanes": 2}),
        ("intersection", {}),
        ("intersection", {"scenario.lanes_per_direction": 3}),
    ],
)
def test_lanes_follow_our_centre_lines(tmp_path, scenario, sets):
    _, layout, net, sumo_net = _setup(tmp_path, scenario, **sets)
    assert len(net.routes) == len(layout.road.lanes)
    for lane in layout.road.lanes:
        shapes = _route_shapes(sumo_net, net.routes[lane.id])
        for p in lane.position(np.linspace(0.0, lane.length, 60)):
            assert min(_dist_to_polyline(p[None], sh) for sh in shapes) < 0.02, lane.name
        assert net.lane_of(net.routes[lane.id].id, net.routes[lane.id].lane_index) == lane.id


def test_intersection_signal_matches_ours(tmp_path):
    _, layout, net, sumo_net = _setup(tmp_path, "intersection")
    tls = sumo_net.getTLS(net.tls)
    state = tls.getPrograms()["safe_rmm"].getPhases()[0].state
    assert len(state) == len(layout.road.lanes)
    for lane in layout.signal.red:
        assert state[lane] == "r"
    for lane in layout.signal.green:
        assert state[lane] in "Gg"
    for in_lane, out_lane, link in tls.getConnections():  # link index = our lane id
        route = net.routes[link]
        assert in_lane.getID() == f"{route.edges[0]}_{route.lane_index}"
        assert out_lane.getEdge().getID() == route.edges[1]


def test_network_is_cached_by_config(tmp_path):
    cfg, _, net, _ = _setup(tmp_path, "highway")
    stamp = net.net_file.stat().st_mtime_ns
    build_network.cache_clear()
    again = build_network(cfg.scenario, cfg.env.sumo.exit_extension, str(tmp_path))
    assert again.net_file == net.net_file and again.net_file.stat().st_mtime_ns == stamp
    wider = load_config("highway", sets=[f"scenario.n_lanes={cfg.scenario.n_lanes + 1}"])
    other = build_network(wider.scenario, cfg.env.sumo.exit_extension, str(tmp_path))
    assert other.net_file != net.net_file
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        [net.net_file.parent.name, other.net_file.parent.name]
    )
    build_network.cache_clear()
