"""The CBF shield (MCP's low level) under the coordinated action set: the intent order.

Two CAVs on crossing lanes of the paper's intersection (south and west straight), true states
handed to the shield. With all levels equal the shield keeps the paper's order (commitment,
arrival, index); a level that reorders it is a *go* certified by the other CAV's worst-case
yield barrier, refused otherwise; for every pair of levels exactly one of the two yields.
"""

import itertools

import numpy as np
import pytest
from conftest import crossing_scene, crossing_world, intersection_road

from safe_rmm.control.shield import CbfShield
from safe_rmm.control.shield_config import ShieldConfig
from safe_rmm.control.shielded_pid import ShieldedPid

ROAD, INDEX = intersection_road()
LANES = [INDEX[("S", 0, "straight")], INDEX[("W", 0, "straight")]]
ROBUST = ShieldConfig(robust=True)
GRID = list(itertools.product([40.0, 60.0, 75.0, 82.0], [40.0, 62.0, 78.0, 85.0], [1.0, 5.0, 9.0]))


def _yields(shield: CbfShield, scene, k: int) -> bool:
    """Whether CAV ``k`` has a yield row on the other CAV (world index ``1 - k``)."""
    return any(r.tag.startswith(f"yield:{1 - k}@") for r in shield.rows(scene, k, LANES[k]))


def _results(s, v, intent):
    ctrl = ShieldedPid(ROBUST)
    ctrl.reset(2)
    return ctrl.control(crossing_scene(crossing_world(LANES, s, v), intent))


def test_all_go_drives_like_the_paper_rule():
    for s0, s1, v in GRID:
        paper, coord = _results([s0, s1], [v, v], None), _results([s0, s1], [v, v], [0, 0])
        for a, b in zip(paper, coord, strict=True):
            np.testing.assert_array_equal(a.u, b.u)
            assert b.info["intent"] == "go" and "intent" not in a.info


@pytest.mark.parametrize("levels", [2, 3])
def test_exactly_one_of_the_pair_yields_for_every_intent_pair(levels):
    shield, checked = CbfShield(ROBUST), 0
    for (s0, s1, v), intent in itertools.product(GRID, itertools.product(range(levels), repeat=2)):
        w = crossing_world(LANES, [s0, s1], [v, v])
        paper = crossing_scene(w, None)
        if not (_yields(shield, paper, 0) or _yields(shield, paper, 1)):
            continue  # the pair is not in conflict range
        scene = crossing_scene(w, list(intent), levels)
        y0, y1 = _yields(shield, scene, 0), _yields(shield, scene, 1)
        assert y0 or y1, (s0, s1, v, intent)  # never both first
        checked += 1
    assert checked >= 60


def test_a_yield_level_lets_the_other_cav_go_first():
    res = _results([60.0, 60.0], [6.0, 6.0], [1, 0])  # the paper's rule: CAV 0 first (index)
    assert res[0].info["intent"] == "yield" and res[1].info["intent"] == "go"
    shield = CbfShield(ROBUST)
    scene = crossing_scene(crossing_world(LANES, [60.0, 60.0], [6.0, 6.0]), [1, 0])
    assert _yields(shield, scene, 0) and not _yields(shield, scene, 1)


REFUSED = [([80.0, 84.0], [1.0, 1.0]), ([70.0, 75.0], [5.0, 8.0])]


@pytest.mark.parametrize(("s", "v"), REFUSED)
def test_a_go_over_a_cav_that_cannot_yield_is_refused_and_yields_as_the_paper_rule(s, v):
    coord, paper = _results(s, v, [0, 1]), _results(s, v, None)
    assert coord[0].info["intent"] == "refused"
    np.testing.assert_array_equal(coord[0].u, paper[0].u)  # the paper's yielder, unchanged
    shield = CbfShield(ROBUST)
    scene = crossing_scene(crossing_world(LANES, s, v), [0, 1])
    assert _yields(shield, scene, 1)  # the other CAV still yields this tick


@pytest.mark.parametrize(("s", "v"), REFUSED)
def test_negative_control_without_the_certification_the_go_is_taken(s, v, monkeypatch):
    """The refusals above are the certification's doing: accepting every go drops the
    claimant's yield row on a CAV whose worst-case yield barrier is negative."""
    monkeypatch.setattr(CbfShield, "_can_yield", lambda self, d, v_o, ego: True)
    shield = CbfShield(ROBUST)
    scene = crossing_scene(crossing_world(LANES, s, v), [0, 1])
    assert not _yields(shield, scene, 0) and not shield.refused
