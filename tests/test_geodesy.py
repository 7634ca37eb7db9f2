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
    geodetic_to_local,
    haversine_m,
    local_to_geodetic,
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


@settings(max_examples=200, deadline=None)
@given(st.floats(-80.0, 80.0), lon, st.floats(-300e3, 300e3), st.floats(-300e3, 300e3), st.floats(-100, 3000))
def test_the_plane_is_exact_far_from_the_datum(la0, lo0, east, north, alt):
    """The loop's plane round-trips to a micrometre at 300 km (the up component is solved for,
    not dropped) and the point keeps the datum's altitude."""
    datum = Datum(la0, lo0, alt)
    la, lo = local_to_geodetic(east, north, datum)
    assert -180.0 <= lo < 180.0
    e2, n2 = geodetic_to_local(la, lo, datum)
    assert e2 == pytest.approx(east, abs=1e-6) and n2 == pytest.approx(north, abs=1e-6)
    assert enu_to_geodetic(east, north, geodetic_to_enu(la, lo, alt, datum)[2], datum)[2] == pytest.approx(alt, abs=1e-4)


@settings(max_examples=200, deadline=None)
@given(st.floats(-60.0, 60.0), st.floats(179.0, 180.0), st.floats(-2.5, 2.5), st.floats(-2.5, 2.5))
def test_a_fix_across_the_antimeridian_comes_back_unchanged(la0, lo0, dlat, dlon):
    datum = Datum(la0, lo0, 40.0)
    la, lo = la0 + dlat, wrap_180(lo0 + dlon)
    e, n = geodetic_to_local(la, lo, datum)
    assert math.hypot(e, n) < 400e3                       # the short way round, not 40,000 km
    la2, lo2 = local_to_geodetic(e, n, datum)
    assert la2 == pytest.approx(la, abs=1e-9) and abs(wrap_180(lo2 - lo)) < 1e-9


def test_dropping_the_up_component_was_330_m_wrong_at_300_km():
    """The regression: the old conversion (ENU with up = 0) against the plane's, at 300 km."""
    la, lo = local_to_geodetic(300e3, 0.0, KOGANEI)
    la_old, lo_old, _ = enu_to_geodetic(300e3, 0.0, 0.0, KOGANEI)
    assert ellipsoidal_distance_m(la, lo, la_old, lo_old) > 300.0
    e, n = geodetic_to_local(la, lo, KOGANEI)
    assert e == pytest.approx(300e3, abs=1e-6)


def test_local_conversions_take_arrays():
    la, lo = local_to_geodetic(np.array([0.0, 1e5]), np.array([0.0, -2e5]), KOGANEI)
    assert la.shape == (2,) and la[0] == pytest.approx(KOGANEI.lat_deg) and lo[0] == pytest.approx(KOGANEI.lon_deg)
    e, n = geodetic_to_local(la, lo, KOGANEI)
    assert np.allclose(e, [0.0, 1e5], atol=1e-6) and np.allclose(n, [0.0, -2e5], atol=1e-6)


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


@settings(max_examples=500)
@given(st.one_of(st.floats(allow_nan=True, allow_infinity=False), st.integers(-10**6, 10**6),
                 st.sampled_from([0.0, -0.0, 180.0, -180.0, 360.0, -360.0, 540.0, -1e-17, 359.99999999999994])))
def test_a_scalar_wraps_bit_for_bit_as_an_array(a):
    """The scalar fast path (Python's %) gives exactly what the array path (np.mod) gives."""
    for wrap in (wrap_360, wrap_180):
        scalar, array = wrap(a), wrap(np.array([a], dtype=float))[0]
        assert type(scalar) is float
        assert (math.isnan(scalar) and math.isnan(array)) or scalar == array, (wrap.__name__, a, scalar, array)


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


def test_the_plane_moves_only_for_a_first_fix_far_from_the_map():
    from edge.geodesy import Plane

    near = Plane(KOGANEI)
    assert not near.choose(*local_to_geodetic(500.0, -300.0, KOGANEI), 70.0) and not near.moved
    far = Plane(KOGANEI)
    lat, lon = 33.1268, -117.3273                      # San Diego: 8,956 km away
    assert far.choose(lat, lon, 20.0) and far.moved and far.datum.lat_deg == lat
    assert not far.choose(0.0, 0.0, 0.0) and far.datum.lat_deg == lat      # chosen once
    e, n = far.to_home(12.0, -7.0)                      # a point of the robot's plane in the map's
    assert math.hypot(e, n) > 5e6                       # (a chord, foreshortened: the plane means nothing there)
    back = far.from_home(e, n)
    assert back[0] == pytest.approx(12.0, abs=1e-3) and back[1] == pytest.approx(-7.0, abs=1e-3)
