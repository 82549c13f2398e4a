"""Conflict episodes for the rendered figures (paper Figs. 1, 4): pick a seed, write its GIF.

A *conflict episode* is one in which the scenario really threatens the CAVs. It is chosen by a
method-independent probe -- by default the scripted full-throttle policy (``keep_lane_max``) over
the ``simple`` lane-keeping controller, which ignores everyone -- so that every method is shown
on the same episode. Among the candidate seeds: the first where the probe collides with an HDV,
else the first where it collides at all, else the one where a CAV came closest to another
vehicle (smallest true centre distance, checked after every decision step). Then the method's
own episode from that seed is rendered, with true and perceived positions and the safety
ellipses.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from safe_rmm.env.render import write_gif
from safe_rmm.eval.envspec import EnvSpec
from safe_rmm.eval.episode import EpisodeRecord, run_episode
from safe_rmm.eval.metrics import true_min_barrier
from safe_rmm.eval.policies import PolicySpec
from safe_rmm.eval.render import play_frames

PROBE_POLICY = PolicySpec("scripted", "keep_lane_max")
PROBE_CONTROLLER = "simple"


def min_cav_distance(env) -> float:
    """Smallest true centre distance [m] between a CAV and any other vehicle now."""
    world = env.world
    xy = world.state[:, :2]
    cav = world.cav_idx
    d = np.linalg.norm(xy[cav][:, None, :] - xy[None, :, :], axis=-1)
    d[np.arange(len(cav)), cav] = np.inf
    return float(d.min()) if d.size else float("inf")


@dataclass(frozen=True)
class ConflictProbe:
    """The probe's outcome on one seed: collided, the smallest CAV distance [m], and whether a
    CAV hit an HDV (the scripted threats: red-light runners, the stop-and-go vehicle)."""

    seed: int
    collided: bool
    min_distance: float
    hdv_collision: bool = False


@dataclass(frozen=True)
class ConflictEpisode:
    """A written conflict episode: the GIF ``path``, its ``seed``, the probe that chose it and
    the rendered method's own :class:`EpisodeRecord`."""

    path: Path
    seed: int
    probe: ConflictProbe
    record: EpisodeRecord


def probe_conflicts(
    cfg,
    noise: str,
    seeds: Sequence[int],
    policy: PolicySpec = PROBE_POLICY,
    controller: str = PROBE_CONTROLLER,
) -> list[ConflictProbe]:
    """Play the probe ``policy`` over ``controller`` on every seed (no rendering)."""
    env = EnvSpec(cfg, noise, controller)()
    pol = policy(env)
    out = []
    for s in seeds:
        rec = run_episode(env, pol, int(s), barrier_probe=min_cav_distance)
        kind = env.world.kind
        hdv = any(kind[i] != kind[j] for i, j, *_ in rec.collisions)
        out.append(ConflictProbe(int(s), rec.collided, float(rec.min_true_barrier), hdv))
    return out


def pick_conflict_seed(
    cfg,
    noise: str,
    seeds: Sequence[int],
    policy: PolicySpec = PROBE_POLICY,
    controller: str = PROBE_CONTROLLER,
) -> ConflictProbe:
    """The conflict episode among ``seeds``: the first where the probe hits an HDV, else the
    first probe collision, else the closest approach (ties: the earlier seed in ``seeds``)."""
    if not len(seeds):
        raise ValueError("pick_conflict_seed: no candidate seeds")
    probes = probe_conflicts(cfg, noise, seeds, policy, controller)
    order = sorted(
        range(len(probes)),
        key=lambda k: (
            not probes[k].collided,
            not probes[k].hdv_collision,
            0.0 if probes[k].collided else probes[k].min_distance,
            k,
        ),
    )
    return probes[order[0]]


def conflict_episode(
    cfg,
    policy: PolicySpec,
    controller: str,
    seeds: Sequence[int],
    out,
    noise: str = "err_v",
    label: str | None = None,
    probe_policy: PolicySpec = PROBE_POLICY,
    probe_controller: str = PROBE_CONTROLLER,
    ellipses: bool = True,
) -> ConflictEpisode:
    """Pick the conflict episode among ``seeds`` and write ``policy``'s episode as a GIF.

    Args:
        cfg: the run config (scenario included).
        policy, controller: the method to show (e.g. ``PolicySpec("learned", run=...)`` and
            ``"robust_mpc"``; ``PolicySpec("rule", rule=cfg.rule)``).
        seeds: candidate episode seeds (one seed: render that one).
        out: the GIF path (parents created), e.g. ``episodes/<method>_<scenario>.gif``.
        noise: noise model of the rendered episode and of the probe (default ``err_v``, so the
            frames show perceived positions that are consistently wrong, as in Fig. 1).
        label: caption of every frame, before the noise and seed (default: the method's
            display name when ``out``'s name starts with a method key, else the file stem).
        probe_policy, probe_controller: the method-independent probe that picks the seed.
        ellipses: draw the safety ellipses.
    """
    probe = pick_conflict_seed(cfg, noise, seeds, probe_policy, probe_controller)
    env = EnvSpec(cfg, noise, controller)()
    out = Path(out)
    text = (
        f"{_default_label(out) if label is None else label}  |  noise {noise}  |  seed {probe.seed}"
    )
    record, frames = play_frames(
        env,
        policy(env),
        probe.seed,
        ellipses,
        lambda e: true_min_barrier(e.world, cfg.barrier),
        caption=text,
    )
    out.parent.mkdir(parents=True, exist_ok=True)
    write_gif(frames, str(out), fps=1.0 / cfg.env.decision_period)
    return ConflictEpisode(out, probe.seed, probe, record)


def render_conflict_episode(
    cfg, policy: PolicySpec, controller: str, seeds: Sequence[int], out, **kwargs
) -> Path:
    """:func:`conflict_episode`, returning only the GIF's path (``kwargs``: noise, label...)."""
    return conflict_episode(cfg, policy, controller, seeds, out, **kwargs).path


def _default_label(out: Path) -> str:
    from safe_rmm.eval.table_model import METHOD_NAMES

    for key in sorted(METHOD_NAMES, key=len, reverse=True):
        if out.stem == key or out.stem.startswith(key + "_"):
            return METHOD_NAMES[key]
    return out.stem
