"""``reproduce``'s plan and timer: the noise columns per method, the paper's default columns,
and the timer's sums, saved after each addition and carried over by a resumed invocation."""

from __future__ import annotations

import json

from safe_rmm.eval.reproduce_plan import QUICK, Plan, Timer

PAPER_NOISES = ("none", "rand", "err_v", "err_t")


def test_reproduce_keeps_the_papers_columns_by_default():
    assert Plan.__dataclass_fields__["noises"].default == PAPER_NOISES


def test_adv_policy_is_a_column_of_the_learned_methods_only(tmp_path):
    plan = Plan(out=tmp_path, budget=QUICK, noises=(*PAPER_NOISES, "adv_policy"))
    for method in ("safe_rmm", "safe_mm", "mcp", "mp"):
        assert plan.method_noises(method) == (*PAPER_NOISES, "adv_policy"), method
    assert plan.method_noises("rule") == PAPER_NOISES
    paper = Plan(out=tmp_path, budget=QUICK)
    assert paper.method_noises("rule") == paper.method_noises("mp") == PAPER_NOISES


def test_the_timer_sums_saves_and_resumes(tmp_path):
    path = tmp_path / "timing.json"
    timer = Timer(path)
    timer.add("train/highway/mp", 2.0)
    timer.add("train/highway/mp", 0.5)
    timer.phase("train", 3.0)
    timer.phase("evaluate", 1.25)
    assert timer.parts == {"train/highway/mp": 2.5}
    assert timer.total == 4.25
    saved = json.loads(path.read_text())
    assert saved == {
        "wall": {"train": 3.0, "evaluate": 1.25},
        "total_s": 4.25,
        "parts": timer.parts,
    }

    again = Timer(path)  # a resumed invocation adds to what the first one spent
    again.phase("train", 1.0)
    again.add("evaluate/highway", 4.0)
    assert again.wall == {"train": 4.0, "evaluate": 1.25}
    assert again.parts == {"train/highway/mp": 2.5, "evaluate/highway": 4.0}
    assert json.loads(path.read_text())["total_s"] == 5.25


def test_a_fresh_timer_starts_at_zero(tmp_path):
    timer = Timer(tmp_path / "timing.json")
    assert timer.total == 0 and timer.parts == {} and not (tmp_path / "timing.json").exists()
