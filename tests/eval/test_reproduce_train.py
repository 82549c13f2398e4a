"""``reproduce``'s training phase without training: where the runs go, when a run counts as
finished (enough logged episodes and a checkpoint), the overrides each run gets, and that
``train_all`` trains exactly the unfinished runs of the learned methods."""

from __future__ import annotations

import pytest

from safe_rmm.eval import reproduce_train
from safe_rmm.eval.reproduce_plan import Budget, Plan, Timer
from safe_rmm.eval.reproduce_train import _finished, _train_sets, run_dir, train_all

BUDGET = Budget(train_episodes=3, eval_episodes=1, seeds=2)


def _finish(folder, episodes: int, checkpoint: bool = True) -> None:
    (folder / "checkpoints").mkdir(parents=True, exist_ok=True)
    (folder / "log.jsonl").write_text("{}\n" * episodes)
    if checkpoint:
        (folder / "checkpoints" / f"ckpt_{episodes:06d}.json").write_text("{}")


def test_run_folders_are_per_scenario_method_and_seed(tmp_path):
    plan = Plan(out=tmp_path, budget=BUDGET)
    assert run_dir(plan, "highway", "mp", 1) == tmp_path / "runs" / "highway" / "mp" / "seed1"


def test_a_run_is_finished_with_its_episodes_logged_and_a_checkpoint(tmp_path):
    folder = tmp_path / "run"
    assert not _finished(folder, 3)  # nothing yet
    _finish(folder, 2)
    assert not _finished(folder, 3)  # too few episodes
    _finish(folder, 3, checkpoint=False)
    (folder / "checkpoints" / "ckpt_000002.json").unlink()
    assert not _finished(folder, 3)  # no checkpoint
    _finish(folder, 3)
    assert _finished(folder, 3)
    assert _finished(folder, 2)  # more than asked counts


def test_each_run_gets_the_plans_overrides_then_the_budget():
    plan = Plan(out=None, budget=BUDGET, sets=("scenario.n_cavs=2",))
    assert _train_sets(plan, 4) == ["scenario.n_cavs=2", "train.episodes=3", "train.workers=4"]
    on_ray = Plan(out=None, budget=BUDGET, ray="auto")
    assert _train_sets(on_ray, 1)[-1] == "train.ray_address=auto"


@pytest.mark.parametrize("workers", [1, 2])
def test_train_all_trains_exactly_the_unfinished_runs(tmp_path, monkeypatch, workers):
    plan = Plan(
        out=tmp_path,
        budget=BUDGET,
        scenarios=("highway",),
        methods=("mp", "rule", "safe_mm"),
        workers=workers,
        progress=False,
    )
    for method, seed in (("mp", 0), ("mp", 1), ("safe_mm", 1)):
        _finish(run_dir(plan, "highway", method, seed), BUDGET.train_episodes)
    trained = []

    def fake_train_one(plan, scenario, method, seed, workers, progress):
        trained.append((scenario, method, seed))
        return f"train/{scenario}/{method}", 1.0

    # one unfinished run goes the serial way, whatever plan.workers is
    monkeypatch.setattr(reproduce_train, "_train_one", fake_train_one)
    timer = Timer(tmp_path / "timing.json")
    runs = train_all(plan, timer)
    assert runs == {
        "highway": {
            "mp": [run_dir(plan, "highway", "mp", s) for s in (0, 1)],
            "safe_mm": [run_dir(plan, "highway", "safe_mm", s) for s in (0, 1)],
        }
    }  # the rule-based method has no run
    assert trained == [("highway", "safe_mm", 0)]
    assert timer.parts == {"train/highway/safe_mm": 1.0}

    _finish(run_dir(plan, "highway", "safe_mm", 0), BUDGET.train_episodes)
    trained.clear()
    assert train_all(plan, timer) == runs
    assert trained == []  # everything finished: nothing trains again
