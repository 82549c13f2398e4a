"""The details of Table I, per (scenario, noise, method): episodes, collision episodes with the
95 % Clopper-Pearson interval of the collision rate, the efficiency return with its 95 %
percentile bootstrap interval, success rate, fallback (MPC-infeasibility) rate, minimum true
barrier value and mean time until every CAV arrived; in Markdown, LaTeX and CSV.
"""

from __future__ import annotations

import math

from safe_rmm.eval.stats import Summary
from safe_rmm.eval.table_model import (
    NA,
    NOISE_MD,
    NOISE_TEX,
    Fmt,
    TableModel,
    csv_text,
    it,
    mc,
    method_name,
    tex_close,
)

DETAIL_HEAD = (
    "Noise",
    "Method",
    "Episodes",
    "Collision episodes",
    "Collision rate 95% CP [%]",
    "Efficiency return",
    "Return 95% bootstrap",
    "Success [%]",
    "Fallback [%]",
    "Min. true barrier",
    "Time to destination [s]",
)


def _detail_values(model: TableModel, f: Fmt, s: Summary | None) -> list[str]:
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
    return [
        str(s.episodes),
        str(s.collisions),
        ci,
        pm("efficiency_return_mean"),
        rci,
        pm("success_rate", 100, 1),
        pm("fallback_rate", 100, 1),
        f.num(st["min_true_barrier"].min),
        pm("time_to_destination", digits=1),
    ]


def _detail_note(model: TableModel, kind: str) -> str:
    text = (
        "Collision rate: 95% Clopper-Pearson interval; efficiency return: 95% percentile "
        "bootstrap interval of the mean (2000 resamples); fallback: share of CAV decisions "
        "that ended in the controller's safe fallback (MPC infeasible); min. true barrier: "
        "smallest true barrier value over the episodes; time to destination: mean over the "
        "episodes in which every CAV arrived."
    )
    if model.multi:
        text += (
            f" Values are mean ± std over {model.n_seeds} training seeds (the barrier: "
            "minimum over seeds); episodes, collisions and intervals pool the seeds."
        )
    return text.replace("%", r"\%").replace("±", r"$\pm$") if kind == "tex" else text


def details_markdown(model: TableModel, digits: int = 2) -> str:
    f = Fmt("md", digits)
    lines = ["## Table I, details", ""]
    for sc in model.scenarios:
        lines += [
            f"### {sc.capitalize()}",
            "",
            "| " + " | ".join(DETAIL_HEAD) + " |",
            "|---|---|" + "---:|" * (len(DETAIL_HEAD) - 2),
        ]
        for nz in model.noises:
            for m in model.methods:
                vals = [NOISE_MD.get(nz, nz), method_name(m)] + _detail_values(
                    model, f, model.get(sc, nz, m)
                )
                lines.append("| " + " | ".join(vals) + " |")
        lines.append("")
    return "\n".join(lines + [_detail_note(model, "md"), ""])


def details_tex(model: TableModel, digits: int = 2) -> str:
    f = Fmt("tex", digits)
    n = len(DETAIL_HEAD)
    out = [
        r"\begin{table*}[!t]",
        r"\centering",
        r"\caption{Evaluation details}",
        r"\begin{tabular}{ll" + "r" * (n - 2) + "}",
        r"\hline",
        " & ".join(f.text(h) for h in DETAIL_HEAD) + r" \\ \hline",
    ]
    for sc in model.scenarios:
        out.append(mc(n, it(f.text(sc.capitalize()))) + r" \\ \hline")
        for nz in model.noises:
            for m in model.methods:
                vals = [NOISE_TEX.get(nz, f.text(nz)), f.text(method_name(m))] + _detail_values(
                    model, f, model.get(sc, nz, m)
                )
                out.append(" & ".join(vals) + r" \\")
        out.append(r"\hline")
    out += tex_close(_detail_note(model, "tex"), "tab:eval_details", "table*")
    return "\n".join(out)


def details_csv(model: TableModel) -> str:
    fields = [
        "scenario",
        "noise",
        "method",
        "n_seeds",
        "episodes",
        "collision_episodes",
        "collision_rate",
        "collision_rate_lo",
        "collision_rate_hi",
        "efficiency_return_mean",
        "efficiency_return_std",
        "efficiency_return_lo",
        "efficiency_return_hi",
        "success_rate",
        "success_rate_std",
        "fallback_rate",
        "fallback_rate_std",
        "min_true_barrier",
        "time_to_destination",
        "time_to_destination_std",
    ]
    f = Fmt("csv", 0)
    rows = []
    for sc, nz, m, s in model.rows():
        if s is None:
            rows.append([sc, nz, m, 0] + [NA] * (len(fields) - 4))
            continue
        st = s.stats

        def ms(name, st=st, s=s):
            x = st[name]
            return [f.num(x.mean), f.num(x.std) if s.n_seeds > 1 else NA]

        rows.append(
            [
                sc,
                nz,
                m,
                s.n_seeds,
                s.episodes,
                s.collisions,
                f.num(s.collision_rate),
                f.num(s.collision_ci[0]),
                f.num(s.collision_ci[1]),
                *ms("efficiency_return_mean"),
                f.num(s.return_ci[0]),
                f.num(s.return_ci[1]),
                *ms("success_rate"),
                *ms("fallback_rate"),
                f.num(st["min_true_barrier"].min),
                *ms("time_to_destination"),
            ]
        )
    return csv_text(fields, rows)
