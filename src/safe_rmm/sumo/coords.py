"""Pose conversion between SUMO and safe_rmm (numba scalar functions, usable from Python too).

SUMO reports (and ``moveToXY`` takes) the centre of a vehicle's **front bumper** and an angle in
**compass degrees**: clockwise from north (+y), 0 = north, 90 = east. safe_rmm uses the **body
centre** and a heading ``psi`` in **radians**, counter-clockwise from east (+x). With body length
``L`` [m]:

    angle = (90 - degrees(psi)) mod 360,      psi = radians(90 - angle),
    front = centre + (L / 2) (cos psi, sin psi).

(On a curved SUMO lane the body follows the lane behind the front bumper; the straight-body
centre above differs from it by at most L^2 kappa / 8, about 2 cm on our tightest turn.)
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def wrap(angle):
    """``angle`` [rad] wrapped to [-pi, pi)."""
    return (angle + np.pi) % (2.0 * np.pi) - np.pi


@njit(cache=True)
def to_sumo(x, y, psi, length):
    """Centre pose (x, y [m], psi [rad]) -> SUMO (front x, front y [m], angle [deg] in [0, 360))."""
    half = 0.5 * length
    return (x + half * np.cos(psi), y + half * np.sin(psi), (90.0 - np.degrees(psi)) % 360.0)


@njit(cache=True)
def from_sumo(xf, yf, angle, length):
    """SUMO (front x, front y [m], angle [deg]) -> centre (x, y [m], psi [rad] in [-pi, pi))."""
    psi = wrap(np.radians(90.0 - angle))
    half = 0.5 * length
    return xf - half * np.cos(psi), yf - half * np.sin(psi), psi


@njit(cache=True)
def unwrap_near(psi, ref):
    """``psi`` shifted by whole turns to lie within pi of ``ref`` (continuous headings) [rad]."""
    return ref + wrap(psi - ref)
