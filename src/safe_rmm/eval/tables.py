"""The paper's Table I from result cells, in Markdown, CSV and LaTeX (SPEC 8).

:func:`write_tables` writes, from the cells of ``safe-rmm evaluate`` / ``reproduce``:

* ``table.md``, ``table.tex``: Table I. ``layout="paper"`` (default) as in the paper: one block
  of rows per scenario, rows = methods (Safe-RMM, Safe-MM, MCP, MP, RULE, then any other), one
  column per noise model (None, e^rand, ERR^V, ERR^T); ``layout="wide"``: one row per method and
  a column group per scenario x noise. Each entry is "collision episodes, mean discounted
  efficiency return"; per column the fewest collisions (lowest pooled collision rate) and the
  highest return are bold (ties all bold).
* ``table.csv``: the same numbers, one row per (scenario, noise, method) in table order, with
  ``best_collisions`` / ``best_return`` marker columns (1 = best in its column).
* ``table_details.{md,csv,tex}``: per (scenario, noise, method): episodes, collision episodes with
  the 95 % Clopper-Pearson interval of the collision rate, the efficiency return with its 95 %
  percentile bootstrap interval, success rate, fallback (MPC-infeasibility) rate, minimum true
  barrier value and mean time until every CAV arrived.

With several cells per (scenario, noise, method) -- the training seeds, field ``train_seed`` --
values are mean +- std over seeds (the minimum true barrier: the minimum over seeds), "S" is the
pooled number of collision episodes, and the intervals are over the pooled episodes. Missing
values and cells render as "n/a".
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterable, Sequence
from pathlib import Path

from safe_rmm.eval.stats import Summary, aggregate_cells

METHOD_ORDER = ("safe_rmm", "safe_mm", "mcp", "mp", "rule")
METHOD_NAMES = {"safe_rmm": "Safe-RMM", "safe_mm": "Safe-MM", "mcp": "MCP", "mp": "MP",
                "rule": "RULE"}
NOISE_ORDER = ("none", "rand", "err_v", "err_t")
NOISE_MD = {"none": "None", "rand": "e^rand", "err_v": "ERR^V", "err_t": "ERR^T"}
NOISE_TEX = {"none": "None", "rand": r"$e^{\mathrm{rand}}$",
             "err_v": r"$\mathtt{ERR}^{\mathcal{V}}$", "err_t": r"$\mathtt{ERR}^{T}$"}
SCENARIO_ORDER = ("intersection", "highway")
NA = "n/a"
_TEX_ESC = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#",
            "_": r"\_", "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}", "^": r"\^{}"}


def _ordered(found: Iterable[str], order: Sequence[str]) -> list[str]:
    found = list(dict.fromkeys(found))
    return [k for k in order if k in found] + [k for k in found if k not in order]


class _Model:
    """Summaries indexed by (scenario, noise, method), with row/column order and best marks."""

    def __init__(self, cells, methods=None, noises=None, scenarios=None, seed: int = 0):
        self.summaries = aggregate_cells(cells, seed=seed)
        self.by_key = {(s.scenario, s.noise, s.method): s for s in self.summaries}
        keys = list(self.by_key)
        self.scenarios = list(scenarios or _ordered([k[0] for k in keys], SCENARIO_ORDER))
        self.noises = list(noises or _ordered([k[1] for k in keys], NOISE_ORDER))
        self.methods = list(methods or _ordered([k[2] for k in keys], METHOD_ORDER))
        self.multi = any(s.n_seeds > 1 for s in self.summaries)
        self.n_seeds = max((s.n_seeds for s in self.summaries), default=0)
        self.best: dict[tuple[str, str], tuple[set, set]] = {}
        for sc in self.scenarios:
            for nz in self.noises:
                got = [self.by_key[(sc, nz, m)] for m in self.methods
                       if (sc, nz, m) in self.by_key]
                self.best[(sc, nz)] = (
                    _argbest(got, lambda s: s.collision_rate, min),
                    _argbest(got, lambda s: s.mean("efficiency_return_mean"), max))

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


def _argbest(summaries: list[Summary], value, pick) -> set[str]:
    vals = [(s.method, value(s)) for s in summaries]
    vals = [(m, v) for m, v in vals if v is not None and not math.isnan(v)]
    if not vals:
        return set()
    best = pick(v for _, v in vals)
    return {m for m, v in vals if math.isclose(v, best, rel_tol=1e-9, abs_tol=1e-12)}


# --------------------------------------------------------------------------- formatting
class _Fmt:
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
        return f"**{text}**" if self.kind == "md" else _bf(text)

    def text(self, s: str) -> str:
        return "".join(_TEX_ESC.get(ch, ch) for ch in s) if self.kind == "tex" else s


def _mc(n: int, text: str) -> str:
    return rf"\multicolumn{{{n}}}{{c}}{{{text}}}"


def _cline(a: int, b: int) -> str:
    return rf"\cline{{{a}-{b}}}"


def _bf(text: str) -> str:
    return rf"\textbf{{{text}}}"


def _it(text: str) -> str:
    return rf"\textit{{{text}}}"


def method_name(m: str) -> str:
    return METHOD_NAMES.get(m, m)


def _entry(model: _Model, f: _Fmt, sc: str, nz: str, m: str) -> str:
    """One Table I entry: "collisions, return" with the best marks."""
    s = model.get(sc, nz, m)
    if s is None:
        return NA
    bc, br = model.marks(sc, nz, m)
    c, r = s.stats["collision_episodes"], s.stats["efficiency_return_mean"]
    multi = s.n_seeds > 1  # a method without training seeds (RULE) keeps plain values
    coll = f.pm(c.mean, c.std, multi, 1 if multi else 0)
    if multi:
        sigma = r"$\Sigma$" if f.kind == "tex" else "Σ"
        coll += f" ({sigma}{s.collisions})"
    return f"{f.bold(coll, bc)}, {f.bold(f.pm(r.mean, r.std, multi), br)}"


def _note(model: _Model, kind: str) -> str:
    eps = sorted({int(s.stats["episodes"].mean) for s in model.summaries
                  if not math.isnan(s.stats["episodes"].mean)})
    per = "/".join(str(e) for e in eps) or NA
    text = (f"Each entry: number of collision episodes (of {per}); mean discounted efficiency "
            "return (velocity and destination terms). Best per column in bold: fewest "
            "collisions, highest return.")
    if model.multi:
        text += (f" Mean ± std over {model.n_seeds} training seeds; Σ = collision episodes "
                 "pooled over the seeds.")
    return text.replace("±", r"$\pm$").replace("Σ", r"$\Sigma$") if kind == "tex" else text


def _columns(model: _Model, layout: str) -> list[tuple[str | None, str]]:
    if layout == "paper":
        return [(None, nz) for nz in model.noises]
    if layout == "wide":
        return [(sc, nz) for sc in model.scenarios for nz in model.noises]
    raise ValueError(f"layout: unknown {layout!r}; choose 'paper' or 'wide'")


def _blocks(model: _Model, layout: str) -> list[tuple[str | None, list[str]]]:
    """(section scenario or None, row scenarios) per block."""
    if layout == "paper":
        return [(sc, [sc]) for sc in model.scenarios]
    return [(None, model.scenarios)]


def main_markdown(model: _Model, digits: int = 2, layout: str = "paper") -> str:
    f = _Fmt("md", digits)
    cols = _columns(model, layout)
    head = ["Method"] + [(f"{sc.capitalize()}: " if sc else "") + NOISE_MD.get(nz, nz)
                         for sc, nz in cols]
    lines = ["## Table I: evaluation results", "", "| " + " | ".join(head) + " |",
             "|" + "---|" + ":---:|" * len(cols)]
    for section, _ in _blocks(model, layout):
        if section is not None:
            lines.append(f"| *{section.capitalize()}* |" + " |" * len(cols))
        for m in model.methods:
            vals = [_entry(model, f, sc or section, nz, m) for sc, nz in cols]
            lines.append(f"| {method_name(m)} | " + " | ".join(vals) + " |")
    return "\n".join(lines + ["", _note(model, "md"), ""])


def main_tex(model: _Model, digits: int = 2, layout: str = "paper") -> str:
    f = _Fmt("tex", digits)
    cols = _columns(model, layout)
    n = len(cols) + 1
    out = [r"\begin{table}[!t]", r"\centering", r"\renewcommand{\arraystretch}{1.35}",
           r"\caption{Evaluation results in " + " and ".join(
               s.capitalize() for s in model.scenarios) + "}",
           r"\begin{tabular}{l" + "c" * len(cols) + "}", r"\hline"]
    if layout == "paper":
        out += [" & " + _mc(len(cols), "Uncertainty") + r" \\ " + _cline(2, n)]
    else:
        k = len(model.noises)
        groups = [_mc(k, _it(f.text(sc.capitalize()))) for sc in model.scenarios]
        clines = " ".join(_cline(2 + g * k, 1 + (g + 1) * k) for g in range(len(model.scenarios)))
        out += [" & " + " & ".join(groups) + r" \\ " + clines]
    out += ["Method & " + " & ".join(
        _bf(NOISE_TEX.get(nz, f.text(nz))) for _, nz in cols) + r" \\ \hline"]
    for section, _ in _blocks(model, layout):
        if section is not None:
            out.append(_mc(n, _it(f.text(section.capitalize()))) + r" \\ \hline")
        for m in model.methods:
            vals = [_entry(model, f, sc or section, nz, m) for sc, nz in cols]
            out.append(" & ".join([_bf(f.text(method_name(m))), *vals]) + r" \\")
        out.append(r"\hline")
    out += [r"\end{tabular}", r"\par\smallskip{\footnotesize " + _note(model, "tex") + "}",
            r"\label{tab:eval}", r"\end{table}", ""]
    return "\n".join(out)


def main_csv(model: _Model) -> str:
    fields = ["scenario", "noise", "method", "method_name", "n_seeds", "episodes",
              "collision_episodes", "collision_episodes_std", "collision_episodes_pooled",
              "episodes_pooled", "efficiency_return_mean", "efficiency_return_std",
              "best_collisions", "best_return"]
    f = _Fmt("csv", 0)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(fields)
    for sc, nz, m, s in model.rows():
        if s is None:
            w.writerow([sc, nz, m, method_name(m), 0] + [NA] * 9 + [0, 0])
            continue
        c, r, e = (s.stats[k] for k in ("collision_episodes", "efficiency_return_mean",
                                         "episodes"))
        std = (lambda x: f.num(x.std)) if s.n_seeds > 1 else (lambda x: NA)
        bc, br = model.marks(sc, nz, m)
        w.writerow([sc, nz, m, method_name(m), s.n_seeds, f.num(e.mean), f.num(c.mean), std(c),
                    s.collisions, s.episodes, f.num(r.mean), std(r), int(bc), int(br)])
    return buf.getvalue()


# ----------------------------------------------------------------------------- details
DETAIL_HEAD = ("Noise", "Method", "Episodes", "Collision episodes",
               "Collision rate 95% CP [%]", "Efficiency return", "Return 95% bootstrap",
               "Success [%]", "Fallback [%]", "Min. true barrier", "Time to destination [s]")


def _detail_values(model: _Model, f: _Fmt, s: Summary | None) -> list[str]:
    """The detail columns after Noise and Method (see :data:`DETAIL_HEAD`)."""
    if s is None:
        return [NA] * (len(DETAIL_HEAD) - 2)
    st, multi = s.stats, s.n_seeds > 1

    def pm(name, scale=1.0, digits=None):
        x = st[name]
        return f.pm(x.mean * scale, x.std * scale, multi, digits)

    lo, hi = s.collision_ci
    ci = NA if math.isnan(lo) else f"[{f.num(100 * lo, 1)}, {f.num(100 * hi, 1)}]"
    rlo, rhi = s.return_ci
    rci = NA if math.isnan(rlo) else f"[{f.num(rlo)}, {f.num(rhi)}]"
    return [str(s.episodes), str(s.collisions), ci, pm("efficiency_return_mean"), rci,
            pm("success_rate", 100, 1), pm("fallback_rate", 100, 1),
            f.num(st["min_true_barrier"].min), pm("time_to_destination", digits=1)]


def _detail_note(model: _Model, kind: str) -> str:
    text = ("Collision rate: 95% Clopper-Pearson interval; efficiency return: 95% percentile "
            "bootstrap interval of the mean (2000 resamples); fallback: share of CAV decisions "
            "that ended in the controller's safe fallback (MPC infeasible); min. true barrier: "
            "smallest true barrier value over the episodes; time to destination: mean over the "
            "episodes in which every CAV arrived.")
    if model.multi:
        text += (f" Values are mean ± std over {model.n_seeds} training seeds (the barrier: "
                 "minimum over seeds); episodes, collisions and intervals pool the seeds.")
    return text.replace("%", r"\%").replace("±", r"$\pm$") if kind == "tex" else text


def details_markdown(model: _Model, digits: int = 2) -> str:
    f = _Fmt("md", digits)
    lines = ["## Table I, details", ""]
    for sc in model.scenarios:
        lines += [f"### {sc.capitalize()}", "", "| " + " | ".join(DETAIL_HEAD) + " |",
                  "|---|---|" + "---:|" * (len(DETAIL_HEAD) - 2)]
        for nz in model.noises:
            for m in model.methods:
                vals = [NOISE_MD.get(nz, nz), method_name(m)] + _detail_values(
                    model, f, model.get(sc, nz, m))
                lines.append("| " + " | ".join(vals) + " |")
        lines.append("")
    return "\n".join(lines + [_detail_note(model, "md"), ""])


def details_tex(model: _Model, digits: int = 2) -> str:
    f = _Fmt("tex", digits)
    n = len(DETAIL_HEAD)
    out = [r"\begin{table*}[!t]", r"\centering", r"\caption{Evaluation details}",
           r"\begin{tabular}{ll" + "r" * (n - 2) + "}", r"\hline",
           " & ".join(f.text(h) for h in DETAIL_HEAD) + r" \\ \hline"]
    for sc in model.scenarios:
        out.append(_mc(n, _it(f.text(sc.capitalize()))) + r" \\ \hline")
        for nz in model.noises:
            for m in model.methods:
                vals = [NOISE_TEX.get(nz, f.text(nz)), f.text(method_name(m))] + _detail_values(
                    model, f, model.get(sc, nz, m))
                out.append(" & ".join(vals) + r" \\")
        out.append(r"\hline")
    out += [r"\end{tabular}", r"\par\smallskip{\footnotesize " + _detail_note(model, "tex") + "}",
            r"\label{tab:eval_details}", r"\end{table*}", ""]
    return "\n".join(out)


def details_csv(model: _Model) -> str:
    fields = ["scenario", "noise", "method", "n_seeds", "episodes", "collision_episodes",
              "collision_rate", "collision_rate_lo", "collision_rate_hi",
              "efficiency_return_mean", "efficiency_return_std", "efficiency_return_lo",
              "efficiency_return_hi", "success_rate", "success_rate_std", "fallback_rate",
              "fallback_rate_std", "min_true_barrier", "time_to_destination",
              "time_to_destination_std"]
    f = _Fmt("csv", 0)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(fields)
    for sc, nz, m, s in model.rows():
        if s is None:
            w.writerow([sc, nz, m, 0] + [NA] * (len(fields) - 4))
            continue
        st = s.stats

        def ms(name, st=st, s=s):
            x = st[name]
            return [f.num(x.mean), f.num(x.std) if s.n_seeds > 1 else NA]

        w.writerow([sc, nz, m, s.n_seeds, s.episodes, s.collisions, f.num(s.collision_rate),
                    f.num(s.collision_ci[0]), f.num(s.collision_ci[1]),
                    *ms("efficiency_return_mean"), f.num(s.return_ci[0]), f.num(s.return_ci[1]),
                    *ms("success_rate"), *ms("fallback_rate"),
                    f.num(st["min_true_barrier"].min), *ms("time_to_destination")])
    return buf.getvalue()


# ------------------------------------------------------------------------- entry point
def write_tables(cells: Iterable[dict], out_dir, layout: str = "paper", digits: int = 2,
                 seed: int = 0, methods: Sequence[str] | None = None,
                 noises: Sequence[str] | None = None,
                 scenarios: Sequence[str] | None = None) -> list[Path]:
    """Write ``table.{md,csv,tex}`` and ``table_details.{md,csv,tex}`` into ``out_dir``.

    Args:
        cells: result cells (:func:`safe_rmm.eval.evaluate.summarise`, plus ``method`` and
            optionally ``train_seed``); cells sharing (scenario, noise, method) are seeds.
        layout: ``"paper"`` (a row block per scenario) or ``"wide"`` (scenario x noise columns).
        digits: decimals of returns and barrier values; seed: the bootstrap seed.
        methods, noises, scenarios: force the rows / columns (default: those present, in the
            paper's order, then any others); absent combinations render "n/a".

    Returns:
        The six paths written.
    """
    model = _Model(list(cells), methods, noises, scenarios, seed)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    texts = {"table.md": main_markdown(model, digits, layout),
             "table.csv": main_csv(model),
             "table.tex": main_tex(model, digits, layout),
             "table_details.md": details_markdown(model, digits),
             "table_details.csv": details_csv(model),
             "table_details.tex": details_tex(model, digits)}
    paths = []
    for name, text in texts.items():
        path = out / name
        path.write_text(text, encoding="utf-8")
        paths.append(path)
    return paths
