"""Evaluation cells: a (scenario, noise, policy, controller) over paired episode seeds."""

from __future__ import annotations

import numpy as np

from safe_rmm.eval.episode import SpawnFailure

NOISE_MODELS = ("none", "rand", "err_v", "err_t")


def episode_seeds(seed: int, episodes: int) -> list[int]:
    """The episode seeds of an evaluation: identical for every method, controller and noise."""
    return [int(s) for s in np.random.SeedSequence(seed).generate_state(episodes, np.uint32)]


def summarise(records: list, **labels) -> dict:
    """One result cell from episode records (labels: scenario, noise, policy, ...).

    ``records`` may hold :class:`~safe_rmm.eval.episode.SpawnFailure` entries (seeds the
    scenario could not spawn): they are listed under ``spawn_failures`` and kept out of every
    other field (``episodes`` counts the episodes played). ``collision_episodes`` counts every
    played episode in which a CAV collided; ``collision_episodes_safe_spawn`` only those that
    started inside the robust controller's safe set (``unsafe_spawn_episodes`` did not);
    ``hdv_collision_*`` count onsets between two HDVs, which the CAV counts leave out.
    """
    failed = [r for r in records if isinstance(r, SpawnFailure)]
    records = [r for r in records if not isinstance(r, SpawnFailure)]
    return {
        **labels,
        "episodes": len(records),
        "collision_episodes": int(sum(r.collided for r in records)),
        "collision_events": int(sum(r.collision_events for r in records)),
        "efficiency_return_mean": float(np.mean([r.efficiency_return for r in records])),
        "success_rate": float(np.mean([r.success for r in records])),
        "fallback_rate": float(np.mean([r.fallback_rate for r in records])),
        "min_true_barrier": float(np.nanmin([r.min_true_barrier for r in records]))
        if any(np.isfinite(r.min_true_barrier) for r in records)
        else None,
        "unsafe_spawn_episodes": int(sum(not r.spawn_safe for r in records)),
        "collision_episodes_safe_spawn": int(sum(r.collided and r.spawn_safe for r in records)),
        "hdv_collision_episodes": int(sum(r.hdv_collision_events > 0 for r in records)),
        "hdv_collision_events": int(sum(r.hdv_collision_events for r in records)),
        "spawn_failures": [{"seed": f.seed, "error": f.error} for f in failed],
        "episode_seeds": [r.seed for r in records],
        "records": [r.to_dict() for r in records],
    }


def format_table(cells: list[dict]) -> str:
    """A fixed-width text table of result cells."""
    head = (
        f"{'scenario':<13}{'noise':<9}{'policy':<15}{'controller':<15}{'eps':>5}"
        f"{'coll.eps':>9}{'events':>7}{'eff.ret':>9}{'success':>8}{'fallbk':>8}{'min b':>8}"
        f"{'hdv-hdv':>8}{'unsafe sp':>10}"
    )
    lines = [head, "-" * len(head)]
    for c in cells:
        mb = c.get("min_true_barrier")
        lines.append(
            f"{c['scenario']:<13}{c['noise']:<9}{c.get('method', c.get('policy')):<15}"
            f"{c['controller']:<15}{c['episodes']:>5}{c['collision_episodes']:>9}"
            f"{c['collision_events']:>7}{c['efficiency_return_mean']:>9.3f}"
            f"{c['success_rate']:>8.2f}{c['fallback_rate']:>8.3f}"
            f"{(f'{mb:.3f}' if mb is not None else 'n/a'):>8}"
            f"{c.get('hdv_collision_events', 0):>8}{c.get('unsafe_spawn_episodes', 0):>10}"
        )
    return "\n".join(lines)
