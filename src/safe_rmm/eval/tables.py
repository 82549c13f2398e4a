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

import math
from collections.abc import Iterable, Sequence
from pathlib import Path

from safe_rmm.eval.table_details import details_csv, details_markdown, details_tex
from safe_rmm.eval.table_model import (
    NA,
    NOISE_MD,
    NOISE_TEX,
    Fmt,
    TableModel,
    bf,
    cline,
    csv_text,
    it,
    mc,
    method_name,
    tex_close,
)


def _entry(model: TableModel, f: Fmt, sc: str, nz: str, m: str) -> str:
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


def _note(model: TableModel, kind: str) -> str:
    eps = sorted(
        {
            int(s.stats["episodes"].mean)
            for s in model.summaries
            if not math.isnan(s.stats["episodes"].mean)
        }
    )
    per = "/".join(str(e) for e in eps) or NA
    text = (
        f"Each entry: number of collision episodes (of {per}); mean discounted efficiency "
        "return (velocity and destination terms). Best per column in bold: fewest "
        "collisions, highest return."
    )
    if model.multi:
        text += (
            f" Mean ± std over {model.n_seeds} training seeds; Σ = collision episodes "
            "pooled over the seeds."
        )
    return text.replace("±", r"$\pm$").replace("Σ", r"$\Sigma$") if kind == "tex" else text


def _columns(model: TableModel, layout: str) -> list[tuple[str | None, str]]:
    if layout == "paper":
        return [(None, nz) for nz in model.noises]
    if layout == "wide":
        return [(sc, nz) for sc in model.scenarios for nz in model.noises]
    raise ValueError(f"layout: unknown {layout!r}; choose 'paper' or 'wide'")


def _blocks(model: TableModel, layout: str) -> list[tuple[str | None, list[str]]]:
    """(section scenario or None, row scenarios) per block."""
    if layout == "paper":
        return [(sc, [sc]) for sc in model.scenarios]
    return [(None, model.scenarios)]


def main_markdown(model: TableModel, digits: int = 2, layout: str = "paper") -> str:
    f = Fmt("md", digits)
    cols = _columns(model, layout)
    head = ["Method"] + [
        (f"{sc.capitalize()}: " if sc else "") + NOISE_MD.get(nz, nz) for sc, nz in cols
    ]
    lines = [
        "## Table I: evaluation results",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" + ":---:|" * len(cols),
    ]
    for section, _ in _blocks(model, layout):
        if section is not None:
            lines.append(f"| *{section.capitalize()}* |" + " |" * len(cols))
        for m in model.methods:
            vals = [_entry(model, f, sc or section, nz, m) for sc, nz in cols]
            lines.append(f"| {method_name(m)} | " + " | ".join(vals) + " |")
    return "\n".join(lines + ["", _note(model, "md"), ""])


def main_tex(model: TableModel, digits: int = 2, layout: str = "paper") -> str:
    f = Fmt("tex", digits)
    cols = _columns(model, layout)
    n = len(cols) + 1
    out = [
        r"\begin{table}[!t]",
        r"\centering",
        r"\renewcommand{\arraystretch}{1.35}",
        r"\caption{Evaluation results in "
        + " and ".join(s.capitalize() for s in model.scenarios)
        + "}",
        r"\begin{tabular}{l" + "c" * len(cols) + "}",
        r"\hline",
    ]
    if layout == "paper":
        out += [" & " + mc(len(cols), "Uncertainty") + r" \\ " + cline(2, n)]
    else:
        k = len(model.noises)
        groups = [mc(k, it(f.text(sc.capitalize()))) for sc in model.scenarios]
        clines = " ".join(cline(2 + g * k, 1 + (g + 1) * k) for g in range(len(model.scenarios)))
        out += [" & " + " & ".join(groups) + r" \\ " + clines]
    out += [
        "Method & "
        + " & ".join(bf(NOISE_TEX.get(nz, f.text(nz))) for _, nz in cols)
        + r" \\ \hline"
    ]
    for section, _ in _blocks(model, layout):
        if section is not None:
            out.append(mc(n, it(f.text(section.capitalize()))) + r" \\ \hline")
        for m in model.methods:
            vals = [_entry(model, f, sc or section, nz, m) for sc, nz in cols]
            out.append(" & ".join([bf(f.text(method_name(m))), *vals]) + r" \\")
        out.append(r"\hline")
    out += tex_close(_note(model, "tex"), "tab:eval", "table")
    return "\n".join(out)


def main_csv(model: TableModel) -> str:
    fields = [
        "scenario",
        "noise",
        "method",
        "method_name",
        "n_seeds",
        "episodes",
        "collision_episodes",
        "collision_episodes_std",
        "collision_episodes_pooled",
        "episodes_pooled",
        "efficiency_return_mean",
        "efficiency_return_std",
        "best_collisions",
        "best_return",
    ]
    f = Fmt("csv", 0)
    rows = []
    for sc, nz, m, s in model.rows():
        if s is None:
            rows.append([sc, nz, m, method_name(m), 0] + [NA] * 9 + [0, 0])
            continue
        c, r, e = (s.stats[k] for k in ("collision_episodes", "efficiency_return_mean", "episodes"))
        std = (lambda x: f.num(x.std)) if s.n_seeds > 1 else (lambda x: NA)
        bc, br = model.marks(sc, nz, m)
        rows.append(
            [
                sc,
                nz,
                m,
                method_name(m),
                s.n_seeds,
                f.num(e.mean),
                f.num(c.mean),
                std(c),
                s.collisions,
                s.episodes,
                f.num(r.mean),
                std(r),
                int(bc),
                int(br),
            ]
        )
    return csv_text(fields, rows)


# ------------------------------------------------------------------------- entry point
def write_tables(
    cells: Iterable[dict],
    out_dir,
    layout: str = "paper",
    digits: int = 2,
    seed: int = 0,
    methods: Sequence[str] | None = None,
    noises: Sequence[str] | None = None,
    scenarios: Sequence[str] | None = None,
) -> list[Path]:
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
    model = TableModel(list(cells), methods, noises, scenarios, seed)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    texts = {
        "table.md": main_markdown(model, digits, layout),
        "table.csv": main_csv(model),
        "table.tex": main_tex(model, digits, layout),
        "table_details.md": details_markdown(model, digits),
        "table_details.csv": details_csv(model),
        "table_details.tex": details_tex(model, digits),
    }
    paths = []
    for name, text in texts.items():
        path = out / name
        path.write_text(text, encoding="utf-8")
        paths.append(path)
    return paths
