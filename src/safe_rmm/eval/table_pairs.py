"""Paired comparisons of result cells on the same episodes: ``table_pairs.{md,csv}``.

Two comparisons, each the mean difference of the discounted efficiency return over episodes
matched by episode seed (and by training seed where there are several), with its 95 %
t-interval (:func:`~safe_rmm.eval.stats.paired_t`; over episodes, so with one training seed
it does not cover the spread between training seeds):

* **methods**: Safe-RMM minus Safe-MM under every noise model (the worst-case Q's effect);
* **attacks**: every method's return under each noise model minus its noise-free return (what
  the noise costs it), with the change in collision episodes.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path

from safe_rmm.eval.stats import paired_t
from safe_rmm.eval.table_model import csv_text, method_name

PAIRS = (("safe_rmm", "safe_mm"),)
"""(a, b) method pairs compared as a - b under every noise model."""

FIELDS = ("kind", "scenario", "noise", "a", "b", "episodes", "diff", "low", "high", "collisions")


def _returns(cells: list[dict], scenario: str, noise: str, method: str) -> dict:
    """(train_seed, episode seed) -> (efficiency return, collided) of one (scenario, noise,
    method)."""
    out = {}
    for c in cells:
        if (c.get("scenario"), c.get("noise"), c.get("method")) == (scenario, noise, method):
            for r in c.get("records", []):
                out[(c.get("train_seed"), r["seed"])] = (r["efficiency_return"], r["collided"])
    return out


def _row(kind: str, where: tuple[str, str], a: dict, b: dict, names: tuple[str, str]) -> dict:
    both = sorted(set(a) & set(b), key=str)
    m, lo, hi = paired_t(a[k][0] - b[k][0] for k in both)
    hits = sum(a[k][1] for k in both) - sum(b[k][1] for k in both)
    return dict(zip(FIELDS, (kind, *where, *names, len(both), m, lo, hi, hits), strict=True))


def pair_rows(cells: Iterable[dict]) -> list[dict]:
    """The rows of both comparisons (module doc), in the cells' scenario and noise order."""
    cells = list(cells)
    scenarios = list(dict.fromkeys(c["scenario"] for c in cells))
    noises = list(dict.fromkeys(c["noise"] for c in cells))
    methods = list(dict.fromkeys(c["method"] for c in cells))
    rows = []
    for sc in scenarios:
        for a, b in PAIRS:
            for nz in noises:
                got = _returns(cells, sc, nz, a), _returns(cells, sc, nz, b)
                if all(got):
                    rows.append(_row("methods", (sc, nz), *got, (a, b)))
        for m in methods:
            clean = _returns(cells, sc, "none", m)
            for nz in noises:
                noisy = _returns(cells, sc, nz, m)
                if nz != "none" and clean and noisy:
                    rows.append(_row("attacks", (sc, nz), noisy, clean, (m, m)))
    return rows


def _num(x: float, digits: int = 3) -> str:
    return "n/a" if math.isnan(x) else f"{x:+.{digits}f}"


def pairs_markdown(rows: list[dict]) -> str:
    """Both comparisons as Markdown tables."""
    out = ["## Safe-RMM minus Safe-MM (efficiency return, same episodes)", ""]
    out += ["| scenario | noise | episodes | difference | 95 % interval |", "|---|---|---|---|---|"]
    for r in rows:
        if r["kind"] == "methods":
            ci = f"[{_num(r['low'])}, {_num(r['high'])}]"
            out.append(
                f"| {r['scenario']} | {r['noise']} | {r['episodes']} | {_num(r['diff'])} | {ci} |"
            )
    out += ["", "## What each noise costs a method (noisy minus noise-free, same episodes)", ""]
    out += [
        "| scenario | method | noise | episodes | return change | 95 % interval | "
        "collision episodes change |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        if r["kind"] == "attacks":
            ci = f"[{_num(r['low'])}, {_num(r['high'])}]"
            out.append(
                f"| {r['scenario']} | {method_name(r['a'])} | {r['noise']} | {r['episodes']} "
                f"| {_num(r['diff'])} | {ci} | {r['collisions']:+d} |"
            )
    return "\n".join(out) + "\n"


def write_pairs(cells: Iterable[dict], out_dir) -> list[Path]:
    """Write ``table_pairs.md`` and ``table_pairs.csv`` into ``out_dir``; returns the paths."""
    rows = pair_rows(cells)
    out = Path(out_dir)
    texts = {
        "table_pairs.md": pairs_markdown(rows),
        "table_pairs.csv": csv_text(list(FIELDS), [[r[f] for f in FIELDS] for r in rows]),
    }
    for name, text in texts.items():
        (out / name).write_text(text, encoding="utf-8")
    return [out / name for name in texts]
