"""The discrete high-level actions (paper Sec. III-B) and their reference accelerations.

Index 0 ``KEEP_LANE_MAX``, 1 ``CHANGE_LANE_LEFT``, 2 ``CHANGE_LANE_RIGHT``, then ``k`` lane-keeping
actions ``KL_0 .. KL_{k-1}`` with reference acceleration ``level / k * a_max`` (k = 5: 8 actions).

The coordinated action set (``planner.action_set = "coordinated"``) pairs each of these with a
right-of-way intent level ``q`` in ``0 .. L-1`` (0 *go*, ``L-1`` *yield*;
:mod:`safe_rmm.control.order`): action ``q * n_actions(k) + base``. Level 0 holds the paper's
actions at their paper indices.
"""

from __future__ import annotations

KEEP_LANE_MAX, CHANGE_LANE_LEFT, CHANGE_LANE_RIGHT = 0, 1, 2
FIRST_LEVEL = 3


def n_actions(levels: int) -> int:
    """Size of the action space for ``levels`` throttle levels."""
    return FIRST_LEVEL + levels


def action_names(levels: int) -> list[str]:
    """Readable names, index-aligned with the action space."""
    return ["KEEP_LANE_MAX", "CHANGE_LANE_LEFT", "CHANGE_LANE_RIGHT"] + [
        f"KL_{k}" for k in range(levels)
    ]


def reference_accel(action: int, levels: int, a_max: float) -> float:
    """Reference acceleration [m/s^2] of ``action``: ``a_max`` or ``level / levels * a_max``."""
    if action < FIRST_LEVEL:
        return a_max
    level = action - FIRST_LEVEL
    if not 0 <= level < levels:
        raise ValueError(f"action {action} outside 0..{n_actions(levels) - 1}")
    return level / levels * a_max


def n_coordinated(levels: int, intents: int) -> int:
    """Size of the coordinated action space: every base action at every intent level."""
    return n_actions(levels) * intents


def split(action: int, n_base: int) -> tuple[int, int]:
    """(base action, intent level) of a coordinated ``action`` (n_base: the paper's count).
    A negative action counts as ``KEEP_LANE_MAX`` at level 0 (go)."""
    if action < 0:
        return int(action), 0
    return int(action) % n_base, int(action) // n_base


def intent_names(intents: int) -> list[str]:
    """Readable level names: ``go``, ``yield`` (two levels) or ``go``, ``q1``, .., ``yield``."""
    return ["go"] + [f"q{q}" for q in range(1, intents - 1)] + ["yield"]


def coordinated_names(levels: int, intents: int) -> list[str]:
    """Names of the coordinated actions, index-aligned (``KEEP_LANE_MAX/go`` ..)."""
    return [f"{a}/{q}" for q in intent_names(intents) for a in action_names(levels)]
