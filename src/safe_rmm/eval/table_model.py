"""What the result tables share: summaries indexed by (scenario, noise, method) with their row
and column order and best-per-column marks (:class:`TableModel`), the display names, and the
number formatting of each target (Markdown, LaTeX, CSV: :class:`Fmt`).

:mod:`safe_rmm.eval.tables` (Table I) and :mod:`safe_rmm.eval.table_details` (its details)
render a :class:`TableModel`.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterable, Sequence

from safe_rmm.eval.stats import Summary, aggregate_cells

METHOD_ORDER = ("safe_rmm", "safe_mm", "mcp", "mp", "rule")
METHOD_NAMES = {
    "safe_rmm": "Safe-RMM",
    "safe_mm": "Safe-MM",
    "mcp": "MCP",
    "mp": "MP",
    "rule": "RULE",
}
NOISE_ORDER = ("none", "rand", "err_v", "err_t")
NOISE_MD = {"none": "None", "rand": "e^rand", "err_v": "ERR^V", "err_t": "ERR^T"}
NOISE_TEX = {
    "none": "None",
    "rand": r"$e^{\mathrm{rand}}$",
    "err_v": r"$\mathtt{ERR}^{\mathcal{V}}$",
    "err_t": r"$\mathtt{ERR}^{T}$",
}
SCENARIO_ORDER = ("intersection", "highway")
NA = "n/a"
_TEX_ESC = {
    "\\": r"\textbackslash{}",
    "&": r"\&",
    "%": r"\%",
    "$": r"\$",
    "#": r"\#",
    "_": r"\_",
    "{": r"\{",
    "}": r"\}",
    "~": r"\textasciitilde{}",
    "^": r"\^{}",
}


def ordered(found: Iterable[str], order: Sequence[str]) -> list[str]:
    found = list(dict.fromkeys(found))
    return [k for k in order if k in found] + [k for k in found if k not in order]


class TableModel:
    """Summaries indexed by (scenario, noise, method), with row/column order and best marks."""

    def __init__(self, cells, methods=None, noises=None, scenarios=None, seed: int = 0):
        self.summaries = aggregate_cells(cells, seed=seed)
        self.by_key = {(s.scenario, s.noise, s.method): s for s in self.summaries}
        keys = list(self.by_key)
        self.scenarios = list(scenarios or ordered([k[0] for k in keys], SCENARIO_ORDER))
        self.noises = list(noises or ordered([k[1] for k in keys], NOISE_ORDER))
        self.methods = list(methods or ordered([k[2] for k in keys], METHOD_ORDER))
        self.multi = any(s.n_seeds > 1 for s in self.summaries)
        self.n_seeds = max((s.n_seeds for s in self.summaries), default=0)
        self.best: dict[tuple[str, str], tuple[set, set]] = {}
        for sc in self.scenarios:
            for nz in self.noises:
                got = [self.by_key[(sc, nz, m)] for m in self.methods if (sc, nz, m) in self.by_key]
                self.best[(sc, nz)] = (
                    argbest(got, lambda s: s.collision_rate, min),
                    argbest(got, lambda s: s.mean("efficiency_return_mean"), max),
                )

    def get(self, sc: str, nz: str, m: str) -> Summary | None:
        return self.by_key.get((sc, nz, m))

    def marks(self, sc: str, nz: str, m: str) -> tuple[bool, bool]:
        coll, ret = self.best.get((sc, nz), (set(), set()))
        return m in coll, m in ret

    def rows(self):
        """(scenario, noise, method, summary or None) in table order."""
        for sc in self.scenarios:
            for nz in self.noises:
                for m in self.methods:
                    yield sc, nz, m, self.get(sc, nz, m)


def argbest(summaries: list[Summary], value, pick) -> set[str]:
    vals = [(s.method, value(s)) for s in summaries]
    vals = [(m, v) for m, v in vals if v is not None and not math.isnan(v)]
    if not vals:
        return set()
    best = pick(v for _, v in vals)
    return {m for m, v in vals if math.isclose(v, best, rel_tol=1e-9, abs_tol=1e-12)}


# --------------------------------------------------------------------------- formatting
class Fmt:
    """Number formatting for one target: ``md``, ``tex`` or ``csv``."""

    def __init__(self, kind: str, digits: int):
        self.kind, self.digits = kind, digits

    def num(self, x, digits: int | None = None) -> str:
        if x is None or (isinstance(x, float) and math.isnan(x)):
            return NA
        if math.isinf(x):
            sign = "-" if x < 0 else ""
            return {"md": f"{sign}∞", "tex": f"${sign}\\infty$"}.get(self.kind, f"{sign}inf")
        if self.kind == "csv":
            return f"{x:.10g}"
        d = self.digits if digits is None else digits
        return f"{x:.{d}f}"

    def pm(self, mean: float, std: float, multi: bool, digits: int | None = None) -> str:
        if not multi or self.num(mean) == NA:
            return self.num(mean, digits)
        body = f"{self.num(mean, digits)} ± {self.num(std, digits)}"
        return body.replace(" ± ", r" $\pm$ ") if self.kind == "tex" else body

    def bold(self, text: str, on: bool) -> str:
        if not on or text == NA:
            return text
        return f"**{text}**" if self.kind == "md" else bf(text)

    def text(self, s: str) -> str:
        return "".join(_TEX_ESC.get(ch, ch) for ch in s) if self.kind == "tex" else s


def mc(n: int, text: str) -> str:
    return rf"\multicolumn{{{n}}}{{c}}{{{text}}}"


def cline(a: int, b: int) -> str:
    return rf"\cline{{{a}-{b}}}"


def bf(text: str) -> str:
    return rf"\textbf{{{text}}}"


def it(text: str) -> str:
    return rf"\textit{{{text}}}"


def method_name(m: str) -> str:
    return METHOD_NAMES.get(m, m)


def tex_close(note: str, label: str, env: str) -> list[str]:
    """The closing lines of a LaTeX table: end of tabular, the footnote ``note``, ``label``."""
    return [
        r"\end{tabular}",
        r"\par\smallskip{\footnotesize " + note + "}",
        rf"\label{{{label}}}",
        rf"\end{{{env}}}",
        "",
    ]


def csv_text(fields: Sequence[str], rows: Iterable[Sequence]) -> str:
    """CSV with a header row, ``\\n`` line ends."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(fields)
    w.writerows(rows)
    return buf.getvalue()
