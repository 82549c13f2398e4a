"""SUMO <-> safe_rmm pose conversion: front bumper and compass degrees vs centre and radians."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from safe_rmm.sumo.coords import from_sumo, to_sumo, unwrap_near, wrap

finite = st.floats(-1e4, 1e4)


def test_known_poses():
    # heading east: front 2.25 m ahead in +x, compass 90; north: compass 0; west: 270
    assert np.allclose(to_sumo(0.0, 0.0, 0.0, 4.5), (2.25, 0.0, 90.0))
    assert np.allclose(to_sumo(1.0, 2.0, np.pi / 2, 4.5), (1.0, 4.25, 0.0))
    assert np.allclose(to_sumo(0.0, 0.0, np.pi, 4.0), (-2.0, 0.0, 270.0))
    assert np.allclose(to_sumo(0.0, 0.0, -np.pi / 2, 4.0), (0.0, -2.0, 180.0))
    assert np.allclose(from_sumo(2.25, 0.0, 90.0, 4.5), (0.0, 0.0, 0.0))
    assert np.allclose(from_sumo(0.0, -2.0, 180.0, 4.0), (0.0, 0.0, -np.pi / 2))


@given(finite, finite, st.floats(-20.0, 20.0), st.floats(0.5, 20.0))
def test_round_trip(x, y, psi, length):
    xf, yf, angle = to_sumo(x, y, psi, length)
    assert 0.0 <= angle < 360.0
    assert np.isclose(np.hypot(xf - x, yf - y), 0.5 * length)
    x2, y2, psi2 = from_sumo(xf, yf, angle, length)
    assert np.isclose(x2, x, atol=1e-8) and np.isclose(y2, y, atol=1e-8)
    assert abs(wrap(psi2 - psi)) < 1e-9
    assert -np.pi <= psi2 < np.pi


@given(st.floats(-50.0, 50.0), st.floats(-50.0, 50.0))
def test_unwrap_near(psi, ref):
    out = unwrap_near(psi, ref)
    assert abs(out - ref) <= np.pi + 1e-9
    assert abs(wrap(out - psi)) < 1e-9
