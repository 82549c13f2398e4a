"""An independent collision referee for exported episodes (:mod:`safe_rmm.eval.export`).

Re-finds every collision onset of an exported episode with someone else's geometry code:
CommonRoad's drivability checker (``commonroad_dc.pycrcc.RectOBB``, oriented boxes) or shapely
polygons, at every recorded substep, and nothing of the project's own collision code. An onset
is the first frame at which a pair's bodies overlap after a frame at which they did not (the
spawn frame counts as "did not", as in the simulator, which checks from the first substep on).
"""

from __future__ import annotations

import numpy as np


def _corners(pose: np.ndarray, length: np.ndarray, width: np.ndarray) -> np.ndarray:
    """(..., n, 4, 2) body corners from poses (..., n, >=3) and sizes (n,)."""
    c, s = np.cos(pose[..., 2]), np.sin(pose[..., 2])
    hl, hw = 0.5 * length, 0.5 * width
    signs = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1]], dtype=float)
    lon, lat = signs[:, 0] * hl[:, None], signs[:, 1] * hw[:, None]  # (n, 4)
    x = pose[..., 0, None] + lon * c[..., None] - lat * s[..., None]
    y = pose[..., 1, None] + lon * s[..., None] + lat * c[..., None]
    return np.stack([x, y], axis=-1)


def _near(
    pose: np.ndarray, length: np.ndarray, width: np.ndarray, i: int, j: int, slack: float = 1.0
) -> np.ndarray:
    """(T,) frames at which bodies i, j are within their circumscribed circles plus ``slack``."""
    r = 0.5 * (np.hypot(length[i], width[i]) + np.hypot(length[j], width[j])) + slack
    return np.hypot(*(pose[:, i, :2] - pose[:, j, :2]).T) <= r


def overlaps_shapely(pose, length, width, i, j) -> np.ndarray:
    """(T,) bool: bodies i and j intersect (touching counts), by shapely polygons."""
    import shapely

    out = np.zeros(len(pose), dtype=bool)
    frames = np.nonzero(_near(pose, length, width, i, j))[0]
    if len(frames):
        corners = _corners(pose[frames][:, [i, j]], length[[i, j]], width[[i, j]])
        a, b = shapely.polygons(corners[:, 0]), shapely.polygons(corners[:, 1])
        out[frames] = shapely.intersects(a, b)
    return out


def overlaps_commonroad(pose, length, width, i, j) -> np.ndarray:
    """(T,) bool: bodies i and j collide, by CommonRoad's oriented boxes (RectOBB)."""
    from commonroad_dc.pycrcc import RectOBB

    out = np.zeros(len(pose), dtype=bool)
    for t in np.nonzero(_near(pose, length, width, i, j))[0]:
        a = RectOBB(0.5 * length[i], 0.5 * width[i], pose[t, i, 2], pose[t, i, 0], pose[t, i, 1])
        b = RectOBB(0.5 * length[j], 0.5 * width[j], pose[t, j, 2], pose[t, j, 0], pose[t, j, 1])
        out[t] = a.collide(b)
    return out


BACKENDS = {"commonroad": overlaps_commonroad, "shapely": overlaps_shapely}


def onsets(traj: dict, backend: str = "commonroad") -> list[tuple[int, int, float]]:
    """Every collision onset (i, j, time [s]) of an exported episode ``traj``
    (:func:`safe_rmm.eval.export.read_trajectory`), sorted by time then pair."""
    pose, length, width, time = traj["pose"], traj["length"], traj["width"], traj["time"]
    fn, n, out = BACKENDS[backend], pose.shape[1], []
    for i in range(n):
        for j in range(i + 1, n):
            hit = fn(pose, length, width, i, j)
            hit[0] = False  # the simulator checks from the first substep on
            start = hit & ~np.concatenate([[False], hit[:-1]])
            out += [(i, j, float(time[t])) for t in np.nonzero(start)[0]]
    return sorted(out, key=lambda r: (r[2], r[0], r[1]))


def recorded_onsets(traj: dict) -> list[tuple[int, int, float]]:
    """The simulator's own onsets of the file, in the same form."""
    rows = [(int(r[0]), int(r[1]), float(r[2])) for r in traj["collisions"]]
    return sorted(rows, key=lambda r: (r[2], r[0], r[1]))
