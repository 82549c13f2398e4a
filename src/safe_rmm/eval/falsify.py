"""Falsification: search the scenario's parameter ranges for an episode in which a method's
CAVs collide, with CMA-ES (:mod:`cma`) minimising the smallest distance between bodies.

One evaluation is one episode: an episode seed (the discrete structure of the spawn, the noise
and controller streams; :mod:`safe_rmm.eval.falsify_space`) and a point of the unit cube (the
continuous spawn parameters). The objective is the smallest gap [m] between the body of a CAV
and any other body, over the decision steps, and ``-relative speed`` at the first collision
(so a harder one is preferred). CMA-ES restarts on a new episode seed every ``restart_every``
evaluations, or sooner when it converges, until the budget is spent. A point the scenario's
spawn checks reject scores :data:`INVALID`.

Every collision found is written as a case ``DIR/cases/case_NNNN.json`` (everything needed to
play it again: method, config overrides, noise, episode seed, the point and its decoded
state) and classified: ``unavoidable_at_spawn`` when the spawned state was already outside the
robust controller's safe set (smallest true barrier < 0, so its guarantee did not apply), else
``avoidable`` (a counterexample to the guarantee, for a robust method). ``safe-rmm falsify
--replay CASE --out DIR`` plays a case again, checks that it collides the same way and renders
it. The search is saved after every restart and resumes exactly
(:mod:`~safe_rmm.eval.falsify_state`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from safe_rmm.errors import Interrupted
from safe_rmm.eval.envspec import EnvSpec
from safe_rmm.eval.episode import EpisodeRecord, run_episode
from safe_rmm.eval.falsify_space import FixedSpawn, decode, describe, dimension
from safe_rmm.eval.falsify_state import Progress, Search, check_fresh, load, progress_of, save
from safe_rmm.eval.metrics import true_min_barrier
from safe_rmm.eval.policies import PolicySpec
from safe_rmm.files import write_json
from safe_rmm.stop import StopSignals

INVALID = 100.0  # objective of a point whose spawn the scenario rejects


def body_gap(env) -> float:
    """Smallest distance [m] between the body of a CAV of ``env`` and any other body now
    (0: contact)."""
    world = env.world
    st, n = world.state, world.n
    c, s = np.cos(st[:, 2]), np.sin(st[:, 2])
    hl, hw = 0.5 * world.length[:, None], 0.5 * world.width[:, None]
    sl, sw = np.array([1, 1, -1, -1]), np.array([1, -1, -1, 1])
    cx = st[:, 0, None] + sl * hl * c[:, None] - sw * hw * s[:, None]
    cy = st[:, 1, None] + sl * hl * s[:, None] + sw * hw * c[:, None]
    corners = np.stack([cx, cy], axis=-1)  # (n, 4, 2)
    best = np.inf
    for i in world.cav_idx:
        for j in range(n):
            if j != i:
                best = min(best, _poly_gap(corners[i], corners[j]))
    return float(best)


def _poly_gap(a: np.ndarray, b: np.ndarray) -> float:
    """Distance between two convex quadrilaterals (4, 2) that do not overlap (vertex-edge)."""

    def side(p, q):  # distances of points p (4, 2) to the edges of polygon q
        e0, e1 = q, np.roll(q, -1, axis=0)
        d = e1 - e0
        t = np.clip(
            np.einsum("pek,ek->pe", p[:, None, :] - e0[None], d) / np.einsum("ek,ek->e", d, d),
            0.0,
            1.0,
        )
        proj = e0[None] + t[..., None] * d[None]
        return np.linalg.norm(p[:, None, :] - proj, axis=-1).min()

    return min(side(a, b), side(b, a))


@dataclass
class Target:
    """What is falsified: ``cfg`` (run config), ``policy`` over ``controller``, ``noise``;
    ``label`` names it (method or policy) and ``sets`` are the config overrides used."""

    cfg: object
    policy: PolicySpec
    controller: str
    noise: str
    label: str
    sets: list = field(default_factory=list)


def evaluate_point(
    target: Target, env, policy, base_seed: int, u: np.ndarray
) -> tuple[float, EpisodeRecord | None, object]:
    """(objective, episode record or None when invalid, the decoded spawn) of one point."""
    cfg = target.cfg
    base = _scenario_of(cfg).spawn(cfg.scenario, env.layout, _spawn_rng(base_seed), cfg.vehicle)
    sp = decode(cfg.scenario, env.layout, base, u, cfg.vehicle)
    if sp is None:
        return INVALID, None, None
    env.scenario = FixedSpawn(sp)
    try:
        probe = lambda e: true_min_barrier(e.world, cfg.barrier)  # noqa: E731
        rec = run_episode(env, policy, base_seed, barrier_probe=body_gap, spawn_probe=probe)
    finally:
        env.scenario = _scenario_of(cfg)
    if rec.collided:
        return -max(c[3] for c in rec.collisions), rec, sp
    return rec.min_true_barrier, rec, sp  # the probe here is body_gap


def _scenario_of(cfg):
    from safe_rmm.scenarios import SCENARIOS

    return SCENARIOS[cfg.scenario.name]


def _spawn_rng(seed: int) -> np.random.Generator:
    """The generator ``CavEnv.reset(seed)`` gives the scenario's spawn (its first stream)."""
    return np.random.default_rng(np.random.SeedSequence(seed).spawn(1)[0].spawn(4)[0])


def classify(rec: EpisodeRecord) -> str:
    """``unavoidable_at_spawn`` (started outside the safe set) or ``avoidable``."""
    return "unavoidable_at_spawn" if not rec.spawn_safe else "avoidable"


def falsify(
    target: Target,
    search: Search,
    out,
    progress: bool = True,
    resume: bool = False,
    force: bool = False,
) -> dict:
    """Spend ``search.budget`` episodes searching for collisions; writes ``out/falsify.json``
    (after every restart: :mod:`~safe_rmm.eval.falsify_state`) and one case per colliding
    episode under ``out/cases/``; returns the summary. ``resume`` continues the search saved in
    ``out`` (``target`` must be its :func:`saved_target`; a search whose budget is spent is
    returned as saved, untouched); without it an earlier search there is refused unless
    ``force``. SIGINT or SIGTERM stop it after the evaluation under way, with the
    search saved (:class:`~safe_rmm.errors.Interrupted` says how to resume)."""
    out = Path(out)
    if resume:
        state = load(out)
        if len(state["history"]) >= search.budget:
            print(
                f"{out}: already complete ({len(state['history'])} of {search.budget} "
                "evaluations); nothing to do (--budget N --resume with a larger N extends it)"
            )
            return state
        found = progress_of(state)
    else:
        check_fresh(out, force)
        found = Progress()
    found.begin_session()
    (out / "cases").mkdir(parents=True, exist_ok=True)
    env = EnvSpec(target.cfg, target.noise, target.controller)()
    run = _Run(target, search, out, env, target.policy(env), found, progress)
    with StopSignals("stopping after this evaluation; the search so far is saved") as stop:
        run.stop = stop
        for restart, base_seed in enumerate(_episode_seeds(search)):
            if found.used >= search.budget or stop.signum:
                break
            if restart < found.restarts_done:
                continue
            if run.restart(restart, base_seed):
                found.restarts_done = restart + 1
            run.save()
    if progress:
        print()
    summary = run.save()
    if stop.signum:
        raise Interrupted(
            f"falsify stopped after {found.used} of {search.budget} evaluations; the search is "
            f"saved in {out}: safe-rmm falsify --out {out} --resume",
            stop.signum,
        )
    return summary


def _episode_seeds(search: Search) -> list[int]:
    """The episode seed of each restart (word r of ``SeedSequence(seed)``: the same for any
    budget)."""
    return [int(x) for x in np.random.SeedSequence(search.seed).generate_state(search.restarts())]


@dataclass
class _Run:
    """One falsification under way: what it searches, where it writes, what it found."""

    target: Target
    search: Search
    out: Path
    env: object
    policy: object
    found: Progress
    show: bool
    stop: StopSignals | None = None

    def restart(self, restart: int, base_seed: int) -> bool:
        """Play CMA-ES restart ``restart`` on episode seed ``base_seed`` until its evaluations
        (``restart_every``), its convergence, the budget or a stop signal; True when it
        finished (neither the budget nor a signal cut it short)."""
        import cma

        search, found = self.search, self.found
        es = cma.CMAEvolutionStrategy(
            np.full(dimension(self.target.cfg.scenario), 0.5),
            0.3,
            {"bounds": [0.0, 1.0], "seed": restart + 1 + search.seed * 1000, "verbose": -9},
        )
        spent = 0
        while found.used < search.budget and spent < search.restart_every and not es.stop():
            xs = es.ask()
            xs = xs[: search.budget - found.used]
            scores = []
            for u in xs:
                if self.stop is not None and self.stop.signum:
                    return False
                scores.append(self.evaluate(restart, base_seed, np.asarray(u)))
                spent += 1
            if len(xs) < es.popsize:  # the budget ran out inside a generation
                return False
            es.tell(xs, scores)
        return spent >= search.restart_every or bool(es.stop())

    def evaluate(self, restart: int, base_seed: int, u: np.ndarray) -> float:
        """One evaluation, recorded (and its case written when it collides)."""
        found = self.found
        f, rec, sp = evaluate_point(self.target, self.env, self.policy, base_seed, u)
        found.history.append({"evaluation": found.used + 1, "restart": restart, "objective": f})
        found.note_best(restart, f, base_seed, [float(x) for x in u])
        if rec is not None and rec.collided:
            case = _write_case(self.target, self.out, len(found.cases), base_seed, u, rec, sp)
            found.cases.append({"path": case["path"], "class": case["class"], "restart": restart})
        if self.show:
            print(
                f"\r{found.used}/{self.search.budget} evaluations, best {found.best()[0]:.3f}, "
                f"{len(found.cases)} collisions",
                end="",
                flush=True,
            )
        return f

    def save(self) -> dict:
        """Write the state file; returns the summary."""
        summary = _summary(self.target, self.search, self.found)
        save(self.out, summary, self.found, self.search, target_record(self.target))
        return summary


def _summary(target: Target, search: Search, found: Progress) -> dict:
    classes = [c["class"] for c in found.cases]
    history = found.history
    best = found.best()
    return {
        "method": target.label,
        "controller": target.controller,
        "noise": target.noise,
        "scenario": target.cfg.scenario.name,
        "sets": list(target.sets),
        "budget": search.budget,
        "evaluations": found.used,
        "invalid": sum(h["objective"] == INVALID for h in history),
        "collisions": len(found.cases),
        "avoidable": classes.count("avoidable"),
        "unavoidable_at_spawn": classes.count("unavoidable_at_spawn"),
        "first_collision_at": next((h["evaluation"] for h in history if h["objective"] <= 0), None),
        "best_objective": best[0],
        "best": best[1],
        "cases": [c["path"] for c in found.cases],
        "history": history,
    }


def target_record(target: Target) -> dict:
    """What a case file and the state file record of ``target`` (:func:`saved_target` reads
    it back)."""
    return {
        "method": target.label,
        "controller": target.controller,
        "policy": {k: v for k, v in vars(target.policy).items() if k != "rule"},  # in config
        "noise": target.noise,
        "scenario": target.cfg.scenario.name,
        "sets": list(target.sets),
        "config": target.cfg.model_dump(mode="json"),
    }


def saved_target(record: dict) -> Target:
    """The :class:`Target` of a :func:`target_record` (a case file or a state file's
    ``target``)."""
    from safe_rmm.config import validate
    from safe_rmm.settings import Config

    cfg = validate(Config, record["config"])
    policy = record["policy"]
    return Target(
        cfg,
        PolicySpec(**policy, rule=cfg.rule if policy["kind"] == "rule" else None),
        record["controller"],
        record["noise"],
        record["method"],
        record["sets"],
    )


def _write_case(
    target: Target, out: Path, k: int, base_seed: int, u, rec: EpisodeRecord, sp
) -> dict:
    path = out / "cases" / f"case_{k:04d}.json"
    case = {
        "class": classify(rec),
        **target_record(target),
        "episode_seed": int(base_seed),
        "u": [float(x) for x in u],
        "spawn": describe(target.cfg.scenario, sp),
        "spawn_barrier": rec.spawn_barrier,
        "collisions": rec.collisions,
        "path": str(path),
        "replay": f"safe-rmm falsify --replay {path} --out {out / 'replay'}",
    }
    write_json(path, case)
    return case


def replay(case_path, out) -> tuple[EpisodeRecord, Path, bool]:
    """Play a case again; returns its record, the rendered GIF and whether the collisions are
    those of the case file."""
    from safe_rmm.env.render import write_gif
    from safe_rmm.eval.render import play_frames

    case = json.loads(Path(case_path).read_text())
    target = saved_target(case)
    cfg = target.cfg
    env = EnvSpec(cfg, target.noise, target.controller)()
    base = _scenario_of(cfg).spawn(
        cfg.scenario, env.layout, _spawn_rng(case["episode_seed"]), cfg.vehicle
    )
    env.scenario = FixedSpawn(
        decode(cfg.scenario, env.layout, base, np.asarray(case["u"]), cfg.vehicle)
    )
    rec, frames = play_frames(env, target.policy(env), case["episode_seed"])
    gif = Path(out) / (Path(case_path).stem + ".gif")
    gif.parent.mkdir(parents=True, exist_ok=True)
    write_gif(frames, str(gif), fps=1.0 / cfg.env.decision_period)
    same = [list(c) for c in rec.collisions] == [list(c) for c in case["collisions"]]
    return rec, gif, same
