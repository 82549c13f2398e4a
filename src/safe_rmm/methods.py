"""The ``METHODS`` registry: each method is a (high-level policy, low-level controller) pair.

| method    | high level                                   | low level            |
|-----------|----------------------------------------------|----------------------|
| safe_rmm  | robust MAPPO (worst-case Q + regulariser)    | robust MPC-CBF       |
| safe_mm   | MAPPO                                        | robust MPC-CBF       |
| mcp       | MAPPO, actions masked by the CBF shield      | PID + CBF shield     |
| mp        | MAPPO                                        | PID                  |
| rule      | rule-based safe sequencing / MOBIL           | robust MPC-CBF       |

Learned methods differ only in their ``train`` overrides (of :class:`TrainConfig`) and their
controller name (:data:`safe_rmm.control.registry.CONTROLLERS`); nothing is copied per method.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class Method:
    """One registry entry.

    Attributes:
        name: registry key.
        policy: ``"mappo"`` (learned) or ``"rule"``.
        controller: controller registry name.
        train: TrainConfig field defaults for this method (learned methods only).
    """

    name: str
    policy: str
    controller: str
    train: dict = field(default_factory=dict)

    @property
    def learned(self) -> bool:
        return self.policy == "mappo"


METHODS: dict[str, Method] = {
    "safe_rmm": Method("safe_rmm", "mappo", "robust_mpc", {"kappa_max": 0.5, "reg_weight": 0.1}),
    "safe_mm": Method("safe_mm", "mappo", "robust_mpc"),
    "mcp": Method("mcp", "mappo", "pid_shield"),
    "mp": Method("mp", "mappo", "pid"),
    "rule": Method("rule", "rule", "robust_mpc"),
}
LEARNED = tuple(m for m, v in METHODS.items() if v.learned)


def get_method(name: str) -> Method:
    if name not in METHODS:
        raise ValueError(f"method: unknown {name!r}; choose from {sorted(METHODS)}")
    return METHODS[name]
