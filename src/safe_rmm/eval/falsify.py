"""Falsification: search the scenario's parameter ranges for an episode in which a method's
CAVs collide, with CMA-ES (:mod:`cma`) minimising the smallest distance between bodies.

One evaluation is one episode: an episode seed (the discrete structure of the spawn, the noise
and controller streams; :mod:`safe_rmm.eval.falsify_space`) and a point of the unit cube (the
continuous spawn parameters). The objective is the smallest gap [m] between the body of a CAV
and any other body, over the decision steps, and ``-relative speed`` at the first collision
(so a harder one is preferred). CMA-ES restarts on a new episode seed every ``restart_every``
evaluations. A point the scenario's spawn checks reject scores :data:`INVALID`.

Every collision found is written as a case ``DIR/cases/case_NNNN.json`` (everything needed to
play it again: method, config overrides, noise, episode seed, the point and its decoded
state) and classified: ``unavoidable_at_spawn`` when the spawned state was already outside the
robust controller's safe set (smallest true barrier < 0, so its guarantee did not apply), else
``avoidable`` (a counterexample to the guarantee, for a robust method). ``safe-rmm falsify
--replay CASE --out DIR`` plays a case again, checks that it collides the same way and renders
it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from safe_rmm.eval.envspec import EnvSpec
from safe_rmm.eval.episode import EpisodeRecord, run_episode
from safe_rmm.eval.falsify_space import FixedSpawn, decode, describe, dimension
from safe_rmm.eval.metrics import true_min_barrier
from safe_rmm.eval.policies import PolicySpec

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
    target: Target, budget: int, out, seed: int = 0, restart_every: int = 50, progress: bool = True
) -> dict:
    """Spend ``budget`` episodes searching for collisions; writes ``out/falsify.json`` and one
    case per colliding episode under ``out/cases/``; returns the summary."""
    import cma

    out = Path(out)
    (out / "cases").mkdir(parents=True, exist_ok=True)
    env = EnvSpec(target.cfg, target.noise, target.controller)()
    policy = target.policy(env)
    dim = dimension(target.cfg.scenario)
    seeds = np.random.SeedSequence(seed).generate_state(budget // max(restart_every, 1) + 1)
    used, history, cases, best = 0, [], [], (np.inf, None)
    for restart, base_seed in enumerate(int(x) for x in seeds):
        if used >= budget:
            break
        es = cma.CMAEvolutionStrategy(
            np.full(dim, 0.5),
            0.3,
            {"bounds": [0.0, 1.0], "seed": restart + 1 + seed * 1000, "verbose": -9},
        )
        spent = 0
        while used < budget and spent < restart_every and not es.stop():
            xs = es.ask()
            xs = xs[: budget - used]
            scores = []
            for u in xs:
                f, rec, sp = evaluate_point(target, env, policy, base_seed, np.asarray(u))
                used, spent = used + 1, spent + 1
                scores.append(f)
                history.append({"evaluation": used, "restart": restart, "objective": f})
                if f < best[0]:
                    best = (f, {"seed": base_seed, "u": [float(x) for x in u]})
                if rec is not None and rec.collided:
                    cases.append(_write_case(target, out, len(cases), base_seed, u, rec, sp))
                if progress:
                    print(
                        f"\r{used}/{budget} evaluations, best {best[0]:.3f}, "
                        f"{len(cases)} collisions",
                        end="",
                        flush=True,
                    )
            if len(xs) < es.popsize:  # the budget ran out inside a generation
                break
            es.tell(xs, scores)
    if progress:
        print()
    summary = _summary(target, budget, used, best, cases, history)
    (out / "falsify.json").write_text(json.dumps(summary, indent=1))
    return summary


def _summary(target: Target, budget, used, best, cases, history) -> dict:
    classes = [c["class"] for c in cases]
    return {
        "method": target.label,
        "controller": target.controller,
        "noise": target.noise,
        "scenario": target.cfg.scenario.name,
        "sets": list(target.sets),
        "budget": budget,
        "evaluations": used,
        "invalid": sum(h["objective"] == INVALID for h in history),
        "collisions": len(cases),
        "avoidable": classes.count("avoidable"),
        "unavoidable_at_spawn": classes.count("unavoidable_at_spawn"),
        "first_collision_at": next((h["evaluation"] for h in history if h["objective"] <= 0), None),
        "best_objective": best[0],
        "best": best[1],
        "cases": [c["path"] for c in cases],
        "history": history,
    }


def _write_case(
    target: Target, out: Path, k: int, base_seed: int, u, rec: EpisodeRecord, sp
) -> dict:
    path = out / "cases" / f"case_{k:04d}.json"
    case = {
        "class": classify(rec),
        "method": target.label,
        "controller": target.controller,
        "policy": vars(target.policy),
        "noise": target.noise,
        "scenario": target.cfg.scenario.name,
        "sets": list(target.sets),
        "config": target.cfg.model_dump(mode="json"),
        "episode_seed": int(base_seed),
        "u": [float(x) for x in u],
        "spawn": describe(target.cfg.scenario, sp),
        "spawn_barrier": rec.spawn_barrier,
        "collisions": rec.collisions,
        "path": str(path),
        "replay": f"safe-rmm falsify --replay {path} --out {out / 'replay'}",
    }
    path.write_text(json.dumps(case, indent=1))
    return case


def replay(case_path, out) -> tuple[EpisodeRecord, Path, bool]:
    """Play a case again; returns its record, the rendered GIF and whether the collisions are
    those of the case file."""
    from safe_rmm.config import validate
    from safe_rmm.env.render import write_gif
    from safe_rmm.eval.render import play_frames
    from safe_rmm.settings import Config

    case = json.loads(Path(case_path).read_text())
    cfg = validate(Config, case["config"])
    target = Target(
        cfg,
        PolicySpec(**case["policy"]),
        case["controller"],
        case["noise"],
        case["method"],
        case["sets"],
    )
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
