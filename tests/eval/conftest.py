"""Fixtures of result cells: one training seed, and several (see :mod:`.cells`)."""

from __future__ import annotations

import pytest

from .cells import BASE, make_cell


@pytest.fixture
def single_seed_cells() -> list[dict]:
    """5 methods x 2 scenarios x 4 noises, one seed; RULE has no highway cells (as in the
    paper), MCP intersection err_t is missing; in intersection/rand MP has the best return."""
    cells = []
    for scenario in ("intersection", "highway"):
        for noise in ("none", "rand", "err_v", "err_t"):
            for method, (coll, ret) in BASE.items():
                if (method == "rule" and scenario == "highway") or (
                    method == "mcp" and scenario == "intersection" and noise == "err_t"
                ):
                    continue
                if scenario == "intersection" and noise == "rand" and method == "mp":
                    ret = 3.5
                if scenario == "highway" and noise == "err_v" and method == "safe_mm":
                    coll = 1
                cells.append(make_cell(scenario, noise, method, coll, ret, seed=len(cells)))
    return cells


@pytest.fixture
def multi_seed_cells() -> list[dict]:
    """Intersection, noises none/rand, three training seeds of the learned methods + RULE."""
    cells = []
    for noise in ("none", "rand"):
        for method, (coll, ret) in BASE.items():
            seeds = [None] if method == "rule" else [0, 1, 2]
            for ts in seeds:
                bump = 0 if ts is None else ts
                cells.append(
                    make_cell(
                        "intersection",
                        noise,
                        method,
                        coll + bump % 2,
                        ret + 0.1 * bump,
                        train_seed=ts,
                        seed=bump,
                    )
                )
    return cells
