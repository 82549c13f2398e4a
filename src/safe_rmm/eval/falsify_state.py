"""The saved state of a falsification search, ``DIR/falsify.json``: written after every CMA-ES
restart and whenever the search stops (its budget spent, SIGINT or SIGTERM), so that a search of
hours loses at most one restart, and ``safe-rmm falsify --out DIR --resume`` continues it.

A search (:class:`Search`) is a sequence of restarts, and restart ``r`` plays the same episodes
whatever came before it: its episode seed is word ``r`` of ``SeedSequence(seed)`` and its CMA-ES
seed ``r + 1 + 1000 seed``. A resumed search therefore keeps the restarts that finished, drops
what it has of the first one that did not, and plays that one again from its start: the result
equals that of one uninterrupted search with the same budget. A larger ``--budget`` on a resume
extends the search the same way.

The file is the summary of :func:`~safe_rmm.eval.falsify.falsify` plus the record a resume
needs: ``search`` (budget, seed, restart_every), ``target`` (what is falsified, as a case file
records it), ``restarts_done``, the best point of each restart, the sessions that ran it (with
their commits) and ``complete`` (False while the budget is not spent).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

from safe_rmm.config import ConfigError
from safe_rmm.eval.run_folder import check_flag
from safe_rmm.files import write_json
from safe_rmm.provenance import versions

STATE_FILE = "falsify.json"


@dataclass(frozen=True)
class Search:
    """How a search spends its episodes: ``budget`` evaluations in all, CMA-ES restarts of
    at most ``restart_every`` evaluations (fewer when one converges), each on a new episode
    seed drawn from ``seed``."""

    budget: int = 200
    seed: int = 0
    restart_every: int = 50

    def restarts(self) -> int:
        """The most restarts the budget can start: one per evaluation, since a restart that
        converges (CMA-ES's own stop, e.g. on a flat objective) ends before ``restart_every``
        and the next one takes over, until the budget is spent."""
        return max(self.budget, 1)


@dataclass
class Progress:
    """What a search has found so far: one ``history`` entry per evaluation (``evaluation``,
    ``restart``, ``objective``), the written ``cases`` (``path``, ``class``, ``restart``), the
    best point of each restart (``restart``, ``objective``, ``seed``, ``u``), how many
    restarts finished (``restarts_done``), and the ``sessions`` that ran it (the evaluation
    each started from and its :func:`~safe_rmm.provenance.versions`, commit included)."""

    history: list[dict] = field(default_factory=list)
    cases: list[dict] = field(default_factory=list)
    bests: list[dict] = field(default_factory=list)
    restarts_done: int = 0
    sessions: list[dict] = field(default_factory=list)

    @property
    def used(self) -> int:
        """Evaluations spent."""
        return len(self.history)

    def best(self) -> tuple[float, dict | None]:
        """(objective, point) of the best evaluation (``inf``, None before any)."""
        if not self.bests:
            return math.inf, None
        b = min(self.bests, key=lambda x: x["objective"])
        return b["objective"], {"seed": b["seed"], "u": b["u"]}

    def note_best(self, restart: int, objective: float, seed: int, u: list[float]) -> None:
        """Keep (``objective``, ``seed``, ``u``) as restart ``restart``'s best if it is."""
        mine = [b for b in self.bests if b["restart"] == restart]
        if mine and mine[0]["objective"] <= objective:
            return
        self.bests = [b for b in self.bests if b["restart"] != restart]
        self.bests.append({"restart": restart, "objective": objective, "seed": seed, "u": u})

    def finished_only(self) -> Progress:
        """This progress without the evaluations of the restarts that did not finish."""
        done = self.restarts_done
        return Progress(
            [h for h in self.history if h["restart"] < done],
            [c for c in self.cases if c["restart"] < done],
            [b for b in self.bests if b["restart"] < done],
            done,
            self.sessions,
        )

    def begin_session(self) -> None:
        """Record that a session (a start or a resume) runs the search from here."""
        self.sessions.append({"from_evaluation": self.used, "versions": versions()})


def save(out: Path, summary: dict, progress: Progress, search: Search, target: dict) -> None:
    """Write ``out/falsify.json`` (atomically: a reader sees the old or the new file)."""
    payload = {
        **summary,
        "complete": progress.used >= search.budget,
        "restarts_done": progress.restarts_done,
        "search": asdict(search),
        "target": target,
        "case_records": progress.cases,
        "bests": progress.bests,
        "sessions": progress.sessions,
    }
    write_json(out / STATE_FILE, payload)


def load(out: Path) -> dict:
    """The saved state in ``out`` (a :class:`~safe_rmm.config.ConfigError` naming the file when
    there is none or it is not a search's)."""
    path = out / STATE_FILE
    if not path.exists():
        raise ConfigError(f"--resume: {out} holds no falsification ({STATE_FILE})")
    try:
        state = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ConfigError(f"{path}: unreadable ({exc})") from None
    need = {"search", "target", "history", "case_records", "bests", "restarts_done"}
    if not isinstance(state, dict) or not need <= state.keys():
        missing = sorted(need - set(state)) if isinstance(state, dict) else sorted(need)
        raise ConfigError(f"{path}: not a resumable falsification (no {', '.join(missing)})")
    return state


def progress_of(state: dict) -> Progress:
    """The :class:`Progress` of a saved state, less its unfinished restart."""
    saved = Progress(
        state["history"],
        state["case_records"],
        state["bests"],
        state["restarts_done"],
        state.get("sessions", []),
    )
    return saved.finished_only()


def resumed_search(
    state: dict, out: Path, budget: int | None, seed: int | None, every: int | None
) -> Search:
    """The :class:`Search` saved in ``out``, with a larger ``budget`` if given; a ``seed`` or
    ``restart_every`` given that differs from the saved one is refused, naming it."""
    saved = Search(**state["search"])
    check_flag("--seed", seed, saved.seed, out)
    check_flag("--restart-every", every, saved.restart_every, out)
    if budget is None:
        return saved
    if budget < len(state["history"]):
        raise ConfigError(
            f"--budget {budget}: the search being resumed has spent {len(state['history'])}"
        )
    return Search(budget, saved.seed, saved.restart_every)


def check_fresh(out: Path, force: bool) -> None:
    """Refuse to start a search in ``out`` over an earlier one unless ``force``; with ``force``
    delete that search's files (``falsify.json`` and ``cases/``), nothing else."""
    cases = out / "cases"
    held = [out / STATE_FILE] if (out / STATE_FILE).exists() else []
    held += [cases] if cases.is_dir() and any(cases.iterdir()) else []
    if not held:
        return
    if not force:
        raise ConfigError(
            f"{out} already holds a falsification ({', '.join(p.name for p in held)}): "
            "--resume continues it, --force starts anew and deletes its cases"
        )
    for path in held:
        if path.is_dir():
            for case in path.glob("case_*.json"):
                case.unlink()
        else:
            path.unlink()
