"""Measurement noise from GPS indicators and the fused fix's NMEA uncertainty."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from edge.fusion.noise import error_ellipse, gps_sigma_m, hdop_for

pos = st.floats(0.05, 50.0)


def test_gst_first_then_hdop_then_nothing():
    assert gps_sigma_m(3.0, 4.0, hdop=9.0, uere_m=5.8) == pytest.approx(math.sqrt(12.5))
    assert gps_sigma_m(hdop=1.0, uere_m=4.0) == pytest.approx(4.0 / math.sqrt(2))
    assert gps_sigma_m(0.01, 0.01, uere_m=5.8) == 0.5                      # floored
    assert gps_sigma_m(uere_m=5.8) is None


@given(pos, pos, st.floats(0, 180))
def test_the_ellipse_of_a_rotated_covariance(a, b, theta):
    t = math.radians(theta)
    major = np.array([math.sin(t), math.cos(t)])              # east, north of the major axis
    minor = np.array([math.cos(t), -math.sin(t)])
    big, small = max(a, b), min(a, b)
    cov = big ** 2 * np.outer(major, major) + small ** 2 * np.outer(minor, minor)
    smaj, smin, orient = error_ellipse(cov)
    assert smaj == pytest.approx(big, rel=1e-6) and smin == pytest.approx(small, rel=1e-6)
    if big > small * 1.01:
        d = abs((orient - theta + 90) % 180 - 90)
        assert d < 1e-3


@given(pos, st.floats(1.0, 6.0))
def test_hdop_inverts_the_sigma_of_an_hdop(sigma_axis, uere):
    hdop = hdop_for(np.eye(2) * sigma_axis ** 2, uere)
    assert gps_sigma_m(hdop=hdop, uere_m=uere) == pytest.approx(max(sigma_axis, 0.5))
