"""Trajectory export: every vehicle's true pose and size at every physics substep, one
compressed ``.npz`` file per episode, for an independent collision check (``tests/referee``).

Format (``numpy.load(path)``; version :data:`FORMAT`):

* ``time``: (T,) simulation time [s] of each frame: 0 (the spawn), then the end of every physics
  substep (``env.substep``, 0.01 s by default) up to the end of the episode;
* ``pose``: (T, n, 4) true x [m], y [m], heading psi [rad] and speed v [m/s] of every vehicle
  (world order: CAVs first, then HDVs); the body is the rectangle of ``length`` x ``width``
  centred at (x, y), its long side along psi;
* ``length``, ``width``: (n,) body size [m]; ``kind``: (n,) 0 CAV, 1 HDV;
* ``collisions``: (k, 4) the simulator's own collision onsets, rows (i, j, time [s], relative
  speed [m/s]) with i < j, every pair (HDV-HDV included); an onset at ``time`` is the first frame
  at which the bodies overlap (touching counts);
* ``meta``: a JSON string with the scenario, noise, controller, policy label, episode seed,
  substep and format version.

Recording runs the physics one substep at a time (:meth:`~safe_rmm.sim.world.World.start_trace`)
with the same arithmetic, so an exported episode is the same episode, bit for bit.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from safe_rmm.files import write_atomic

FORMAT = 1


def trajectory_arrays(env, meta: dict) -> dict:
    """The arrays of the format above from ``env``'s finished, traced episode."""
    world = env.world
    if world.trace is None:
        raise ValueError("trajectory export: the episode was not traced (World.start_trace)")
    pose = np.stack(world.trace)
    dt = env.cfg.env.control_period / world.n_substeps(env.cfg.env.control_period)
    rows = [(c.i, c.j, c.time, c.rel_speed) for c in world.collisions]
    return {
        "time": np.arange(len(pose)) * dt,
        "pose": pose,
        "length": np.asarray(world.length, dtype=float),
        "width": np.asarray(world.width, dtype=float),
        "kind": np.asarray(world.kind, dtype=np.int8),
        "collisions": np.array(rows, dtype=float).reshape(-1, 4),
        "meta": np.array(json.dumps({**meta, "substep": dt, "format": FORMAT})),
    }


def write_trajectory(env, path, meta: dict) -> Path:
    """Write ``env``'s traced episode to ``path`` (``.npz``, compressed); returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = trajectory_arrays(env, meta)

    def save(tmp: Path) -> None:
        with open(tmp, "wb") as fh:  # a file object: numpy appends no ".npz" to its name
            np.savez_compressed(fh, **arrays)

    return write_atomic(path, save)


def read_trajectory(path) -> dict:
    """An exported episode as a dict of arrays, ``meta`` decoded."""
    with np.load(path) as data:
        out = {k: data[k] for k in data.files}
    out["meta"] = json.loads(str(out["meta"]))
    return out
