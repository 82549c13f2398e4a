"""The episode summary the environment puts in its infos when an episode ends.

As Gymnasium's ``RecordEpisodeStatistics`` does (``info["episode"]``), so that a learner or an
evaluation needs no driving knowledge to read it: on the last step every agent's info holds
``"episode"`` = {``efficiency_return``: the mean over the CAVs of the discounted efficiency
return (velocity and destination reward terms, discount ``env.gamma``), ``collisions``:
collision onsets involving a CAV, ``collided``: whether there was one, ``success``: the share
of CAVs that arrived uncrashed, ``fallback_rate``: the share of (CAV, decision) pairs whose last
command came from the controller's fallback}.
"""

from __future__ import annotations

import numpy as np

from safe_rmm.sim.world import World


def outcome(world: World, arrived: np.ndarray) -> dict:
    """Collisions involving a CAV, whether there was one, and the share of CAVs (``arrived``
    (n_cav,) bool) that arrived uncrashed."""
    cav = set(world.cav_idx.tolist())
    events = [c for c in world.collisions if c.i in cav or c.j in cav]
    return {
        "collisions": len(events),
        "collided": bool(events),
        "success": float(np.mean(arrived & ~world.crashed[world.cav_idx])),
    }


class EpisodeSummary:
    """Accumulates one episode's efficiency return and fallbacks, decision by decision."""

    def __init__(self, n_cav: int, gamma: float) -> None:
        self.gamma = gamma
        self.efficiency = [0.0] * n_cav
        self.disc, self.fallbacks, self.decisions = 1.0, 0, 0

    def add(self, k: int, terms: dict, fallback: bool) -> None:
        """CAV ``k``'s decision: its reward terms and whether its last command was a fallback."""
        self.efficiency[k] += self.disc * (terms["velocity"] + terms["destination"])
        self.fallbacks += bool(fallback)
        self.decisions += 1

    def end_step(self) -> None:
        self.disc *= self.gamma

    def summary(self, world: World, arrived: np.ndarray) -> dict:
        """The ``infos[agent]["episode"]`` record (module doc)."""
        return {
            "efficiency_return": float(np.mean(self.efficiency)),
            **outcome(world, arrived),
            "fallback_rate": self.fallbacks / max(self.decisions, 1),
        }
