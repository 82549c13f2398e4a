"""Table I writers on hand-made cells: layout, best marks, n/a, CSV round trip, LaTeX shape."""

from __future__ import annotations

import csv
import io
import re

import pytest

from safe_rmm.eval.stats import clopper_pearson
from safe_rmm.eval.tables import write_tables

from .cells import make_cell

NAMES = ["Safe-RMM", "Safe-MM", "MCP", "MP", "RULE"]


def _files(cells, tmp_path, **kw) -> dict[str, str]:
    paths = write_tables(cells, tmp_path, **kw)
    assert [p.name for p in paths] == [
        "table.md",
        "table.csv",
        "table.tex",
        "table_details.md",
        "table_details.csv",
        "table_details.tex",
    ]
    return {p.name: p.read_text(encoding="utf-8") for p in paths}


def _md_rows(md: str) -> list[list[str]]:
    """Body rows (cells) of the markdown tables, header and separator rows excluded."""
    rows = []
    for line in md.splitlines():
        if line.startswith("|") and not line.startswith("|---"):
            rows.append([c.strip() for c in line.strip("|").split("|")])
    return rows


def test_paper_layout_and_best_marks(single_seed_cells, tmp_path):
    md = _files(single_seed_cells, tmp_path)["table.md"]
    rows = _md_rows(md)
    assert rows[0] == ["Method", "None", "e^rand", "ERR^V", "ERR^T"]
    assert [r[0] for r in rows[1:]] == ["*Intersection*", *NAMES, "*Highway*", *NAMES]
    body = {
        ("intersection" if k < 6 else "highway", r[0]): r[1:]
        for k, r in enumerate(rows[1:])
        if not r[0].startswith("*")
    }
    # fewest collisions bold (ties all bold), highest return bold
    assert body[("intersection", "Safe-RMM")][0] == "**0**, **3.20**"
    assert body[("intersection", "Safe-MM")][0] == "**0**, 3.10"
    assert body[("intersection", "MP")][1] == "7, **3.50**"  # MP best return under rand
    assert body[("intersection", "Safe-RMM")][1] == "**0**, 3.20"
    assert body[("highway", "Safe-MM")][2] == "1, 3.10"  # one collision: not best
    assert body[("intersection", "RULE")][0] == "1, 2.40"
    # missing cells
    assert body[("intersection", "MCP")][3] == "n/a"
    assert body[("highway", "RULE")] == ["n/a"] * 4
    assert "of 10" in md


def test_wide_layout(single_seed_cells, tmp_path):
    files = _files(single_seed_cells, tmp_path, layout="wide")
    rows = _md_rows(files["table.md"])
    assert len(rows[0]) == 9 and rows[0][1] == "Intersection: None"
    assert rows[0][8] == "Highway: ERR^T"
    assert [r[0] for r in rows[1:]] == NAMES
    assert rows[5][5:] == ["n/a"] * 4  # RULE on highway
    _check_tex(files["table.tex"])
    with pytest.raises(ValueError):
        write_tables(single_seed_cells, tmp_path, layout="tall")


def test_csv_parses_back(single_seed_cells, tmp_path):
    files = _files(single_seed_cells, tmp_path)
    rows = list(csv.DictReader(io.StringIO(files["table.csv"])))
    assert len(rows) == 2 * 4 * 5
    assert [r["method"] for r in rows[:5]] == ["safe_rmm", "safe_mm", "mcp", "mp", "rule"]
    by = {(r["scenario"], r["noise"], r["method"]): r for r in rows}
    for c in single_seed_cells:
        r = by[(c["scenario"], c["noise"], c["method"])]
        assert int(r["collision_episodes"]) == c["collision_episodes"]
        assert float(r["efficiency_return_mean"]) == pytest.approx(c["efficiency_return_mean"])
        assert int(r["episodes"]) == c["episodes"] and r["n_seeds"] == "1"
    assert by[("intersection", "rand", "mp")]["best_return"] == "1"
    assert by[("intersection", "rand", "safe_rmm")]["best_return"] == "0"
    assert by[("intersection", "rand", "safe_rmm")]["best_collisions"] == "1"
    assert by[("intersection", "err_t", "mcp")]["collision_episodes"] == "n/a"
    assert by[("highway", "none", "rule")]["efficiency_return_mean"] == "n/a"
    det = list(csv.DictReader(io.StringIO(files["table_details.csv"])))
    assert len(det) == 40
    d = {(r["scenario"], r["noise"], r["method"]): r for r in det}[("highway", "none", "mp")]
    lo, hi = clopper_pearson(7, 10)
    assert float(d["collision_rate_lo"]) == pytest.approx(lo, rel=1e-8)
    assert float(d["collision_rate_hi"]) == pytest.approx(hi, rel=1e-8)
    assert float(d["efficiency_return_lo"]) < 2.9 < float(d["efficiency_return_hi"])
    assert float(d["success_rate"]) == pytest.approx(0.3)
    assert float(d["min_true_barrier"]) == pytest.approx(-0.5)


def _check_tex(tex: str) -> None:
    """Balanced braces and environments; every tabular row has the declared column count."""
    depth = 0
    for k, ch in enumerate(tex):
        if ch in "{}" and (k == 0 or tex[k - 1] != "\\"):
            depth += 1 if ch == "{" else -1
            assert depth >= 0
    assert depth == 0
    begins = re.findall(r"\\begin\{(\w+\*?)\}", tex)
    ends = re.findall(r"\\end\{(\w+\*?)\}", tex)
    assert sorted(begins) == sorted(ends)
    assert tex.count("$") % 2 == 0
    spec = re.search(r"\\begin\{tabular\}\{([lcr]+)\}", tex).group(1)
    body = tex.split(r"\begin{tabular}")[1].split(r"\end{tabular}")[0]
    body = body.split("\n", 1)[1]
    for row in body.split(r"\\"):
        row = re.sub(r"\\(hline|cline\{[\d-]+\})", "", row).strip()
        if not row:
            continue
        cols = 0
        for cell in re.split(r"(?<!\\)&", row):
            m = re.match(r"\s*\\multicolumn\{(\d+)\}", cell)
            cols += int(m.group(1)) if m else 1
        assert cols == len(spec), row


def test_tex_is_structurally_sound(single_seed_cells, multi_seed_cells, tmp_path):
    files = _files(single_seed_cells, tmp_path / "one")
    _check_tex(files["table.tex"])
    _check_tex(files["table_details.tex"])
    assert r"\textbf{0}, \textbf{3.20}" in files["table.tex"]
    assert r"$\mathtt{ERR}^{\mathcal{V}}$" in files["table.tex"]
    multi = _files(multi_seed_cells, tmp_path / "multi")
    _check_tex(multi["table.tex"])
    _check_tex(multi["table_details.tex"])
    assert r"$\pm$" in multi["table.tex"] and r"$\Sigma$" in multi["table.tex"]


def test_several_training_seeds(multi_seed_cells, tmp_path):
    files = _files(multi_seed_cells, tmp_path)
    rows = {r[0]: r[1:] for r in _md_rows(files["table.md"])}
    assert list(rows) == ["Method", "*Intersection*", *NAMES]
    assert rows["Method"] == ["None", "e^rand"]
    # MP: collisions 7, 8, 7 over seeds 0, 1, 2; returns 2.9 + 0.1 * seed
    assert rows["MP"][0] == "7.3 ± 0.6 (Σ22), 3.00 ± 0.10"
    assert rows["Safe-RMM"][0] == "**0.3 ± 0.6 (Σ1)**, **3.30 ± 0.10**"
    assert rows["RULE"][0] == "1, 2.40"  # no training seeds: plain values
    assert "over 3 training seeds" in files["table.md"]
    det = {
        (r["noise"], r["method"]): r
        for r in csv.DictReader(io.StringIO(files["table_details.csv"]))
    }
    assert det[("none", "mp")]["n_seeds"] == "3"
    assert det[("none", "mp")]["collision_episodes"] == "22"
    assert det[("none", "mp")]["episodes"] == "30"
    assert float(det[("none", "mp")]["efficiency_return_std"]) == pytest.approx(0.1)
    assert det[("none", "rule")]["efficiency_return_std"] == "n/a"
    main = {(r["noise"], r["method"]): r for r in csv.DictReader(io.StringIO(files["table.csv"]))}
    assert float(main[("none", "mp")]["collision_episodes"]) == pytest.approx(22 / 3)
    assert main[("none", "mp")]["collision_episodes_pooled"] == "22"
    assert "± " in files["table_details.md"]


def test_missing_values_and_empty_input(tmp_path):
    cell = make_cell("highway", "none", "safe_rmm", 0, 3.0)
    cell["min_true_barrier"], cell["records"] = None, []
    bare = {"scenario": "highway", "noise": "rand", "method": "mp"}  # nothing measured
    files = _files([cell, bare], tmp_path / "a")
    rows = {r[0]: r[1:] for r in _md_rows(files["table.md"])}
    assert rows["MP"] == ["n/a", "n/a, n/a"]
    det = _md_rows(files["table_details.md"])
    assert det[1][:2] == ["None", "Safe-RMM"] and det[1][9] == "n/a"  # barrier
    assert det[1][6] == "n/a"  # no records: no bootstrap interval
    for text in _files([], tmp_path / "b").values():
        assert text  # headers and notes, no rows
    _check_tex(files["table.tex"])


def test_infinite_barrier_and_escaping(tmp_path):
    cell = make_cell("highway", "none", "safe_rmm", 0, 3.0)
    cell["min_true_barrier"] = float("inf")
    other = make_cell("highway", "none", "mp", 1, 2.0)
    other["method"] = "my_method"  # an unknown method: after the paper's, name escaped
    files = _files([cell, other], tmp_path)
    assert "∞" in files["table_details.md"] and r"$\infty$" in files["table_details.tex"]
    assert r"my\_method" in files["table.tex"]
    rows = [r[0] for r in _md_rows(files["table.md"])]
    assert rows == ["Method", "*Highway*", "Safe-RMM", "my_method"]
    _check_tex(files["table.tex"])
    _check_tex(files["table_details.tex"])


def test_tex_checker_catches_broken_tables():
    good = "\\begin{tabular}{lc}\n\\hline\nA & B \\\\\n\\end{tabular}"
    _check_tex(good)
    for bad in (
        good.replace("A & B", "A & B & C"),
        good.replace("{lc}", "{lc"),
        good.replace("\\end{tabular}", ""),
    ):
        with pytest.raises((AssertionError, AttributeError, IndexError)):
            _check_tex(bad)
