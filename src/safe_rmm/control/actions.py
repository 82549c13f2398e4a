"""The discrete high-level actions (paper Sec. III-B) and their reference accelerations.

Index 0 ``KEEP_LANE_MAX``, 1 ``CHANGE_LANE_LEFT``, 2 ``CHANGE_LANE_RIGHT``, then ``k`` lane-keeping
actions ``KL_0 .. KL_{k-1}`` with reference acceleration ``level / k * a_max`` (k = 5: 8 actions).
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
