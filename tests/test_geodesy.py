"""Geodesy and angles: pure functions, property-based."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from edge.angles import abs_angle_error, angle_diff, circular_mean_deg, circular_std_deg, unwrap_deg, wrap_180, wrap_360
from edge.geodesy import (
    PAPER_EARTH_RADIUS_M,
    Datum,
    bearing_deg,
    ellipsoidal_distance_m,
    enu_to_geodetic,
    geodetic_to_enu,
    haversine_m,
)

lat = st.floats(-89.0, 89.0, allow_nan=False)
lon = st.floats(-180.0, 180.0, allow_nan=False)
anything = st.floats(-1e6, 1e6, allow_nan=False)
KOGANEI = Datum(35.71, 139.52, 60.0)


@settings(max_examples=200, deadline=None)
@given(lat, lon, st.floats(-5000, 5000), lat, lon)
def test_enu_round_trip(la, lo, h, la0, lo0):
    datum = Datum(la0, lo0, 0.0)
    e, n, u = geodetic_to_enu(la, lo, h, datum)
    la2, lo2, h2 = enu_to_geodetic(e, n, u, datum)
    assert la2 == pytest.approx(la, abs=1e-8) and h2 == pytest.approx(h, abs=1e-3)
    assert abs(wrap_180(lo2 - lo)) < 1e-8


@settings(max_examples=200, deadline=None)
@given(st.floats(-2000, 2000), st.floats(-2000, 2000))
def test_local_enu_matches_distance_and_bearing(east, north):
    assume(math.hypot(east, north) > 1.0)
    la, lo, _ = enu_to_geodetic(east, north, 0.0, KOGANEI)
    d = ellipsoidal_distance_m(KOGANEI.lat_deg, KOGANEI.lon_deg, la, lo)
    assert d == pytest.approx(math.hypot(east, north), rel=1e-4)
    # bearing_deg is spherical: it differs from the ellipsoid's by under 0.2 degrees.
    assert abs_angle_error(bearing_deg(KOGANEI.lat_deg, KOGANEI.lon_deg, la, lo),
                           math.degrees(math.atan2(east, north))) < 0.2


def test_haversine_uses_the_papers_radius():
    assert haversine_m(0.0, 0.0, 1.0, 0.0) == pytest.approx(2 * math.pi * PAPER_EARTH_RADIUS_M / 360)
    assert PAPER_EARTH_RADIUS_M == 6378.1e3


@settings(max_examples=300, deadline=None)
@given(lat, lon, lat, lon)
def test_haversine_is_a_metric_close_to_the_ellipsoid(la1, lo1, la2, lo2):
    d = haversine_m(la1, lo1, la2, lo2)
    assert d >= 0 and d == pytest.approx(haversine_m(la2, lo2, la1, lo1), rel=1e-12, abs=1e-6)
    assert d <= math.pi * PAPER_EARTH_RADIUS_M + 1e-6
    assume(d < 15_000_000)  # Vincenty converges slowly near antipodes
    # A sphere of the equatorial radius is at most 0.67% long (meridians near the equator).
    assert ellipsoidal_distance_m(la1, lo1, la2, lo2) == pytest.approx(d, rel=0.0068, abs=1e-3)


@settings(max_examples=300)
@given(anything)
def test_wraps(a):
    assert 0.0 <= wrap_360(a) < 360.0 and -180.0 <= wrap_180(a) < 180.0
    assert math.isclose(math.cos(math.radians(wrap_360(a))), math.cos(math.radians(a)), abs_tol=1e-6)


@settings(max_examples=300)
@given(anything, anything)
def test_angle_errors_are_wrapped_to_0_180(a, b):
    e = abs_angle_error(a, b)
    assert 0.0 <= e <= 180.0
    assert e == pytest.approx(abs_angle_error(b, a), abs=1e-6)
    assert abs(wrap_180(a - angle_diff(a, b) - b)) < 1e-6


def test_paper_style_error_near_north():
    assert abs_angle_error(359.0, 1.0) == pytest.approx(2.0)  # not 358


def test_unwrap_and_circular_statistics():
    seq = np.array([350.0, 355.0, 0.0, 5.0, 10.0])
    assert np.allclose(unwrap_deg(seq), [350, 355, 360, 365, 370])
    assert abs_angle_error(circular_mean_deg([359.0, 1.0]), 0.0) < 1e-9
    assert circular_std_deg(np.random.default_rng(0).normal(0, 2.0, 20000) % 360) == pytest.approx(2.0, rel=0.05)
