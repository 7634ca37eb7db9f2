"""Calibration, mounting, tilt compensation and declination."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from edge.angles import abs_angle_error
from edge.compass.calibration import CalibrationError, CompassCalibration, fit_calibration
from edge.compass.heading import CompassHeading, magnetic_heading_deg, true_heading_deg
from edge.compass.mounting import orientation_spec, parse_orientation
from firmware_bridge.compass.emulator import EarthFieldModel

angles = st.floats(0, 359.999, allow_nan=False)


def rotation(axis, deg):
    a = np.radians(deg)
    c, s = np.cos(a), np.sin(a)
    x, y, z = axis
    k = np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]])
    return np.eye(3) + s * k + (1 - c) * k @ k


@settings(max_examples=100, deadline=None)
@given(angles)
def test_level_heading_recovers_the_robots_heading(heading):
    model = EarthFieldModel(lambda t: heading)
    assert abs_angle_error(magnetic_heading_deg(model.true_field_robot(0.0)), heading) < 1e-9


@settings(max_examples=100, deadline=None)
@given(angles, st.floats(-30, 30), st.floats(-30, 30))
def test_tilt_compensation_with_an_accelerometer(heading, roll, pitch):
    world_field = EarthFieldModel(lambda t: heading).true_field_robot(0.0)  # level robot frame
    # Body attitude as yaw, then pitch, then roll: the heading is the yaw.
    tilt = rotation((0, 1, 0), pitch) @ rotation((1, 0, 0), roll)
    field_body = tilt.T @ world_field
    up_body = tilt.T @ np.array([0, 0, 1.0])  # what an accelerometer at rest measures
    assert abs_angle_error(magnetic_heading_deg(field_body, up_body), heading) < 1e-6


def test_without_tilt_compensation_a_rolled_robot_reads_wrong():
    field = EarthFieldModel(lambda t: 45.0).true_field_robot(0.0)
    tilt = rotation((1, 0, 0), 20.0)
    assert abs_angle_error(magnetic_heading_deg(tilt.T @ field), 45.0) > 10


def test_mounting_specs():
    assert np.array_equal(parse_orientation("x=forward,y=left,z=up"), np.eye(3))
    m = parse_orientation("x=forward,z=left")  # y = z cross x = left cross forward = down
    assert np.allclose(np.linalg.det(m), 1) and orientation_spec(m) == "x=forward,y=down,z=left"
    with pytest.raises(ValueError, match="mirror"):
        parse_orientation("x=forward,y=right,z=up")
    with pytest.raises(ValueError, match="same way"):
        parse_orientation("x=up,y=up")
    with pytest.raises(ValueError, match="write e.g."):
        parse_orientation("x=sideways,y=left")


@settings(max_examples=30, deadline=None)
@given(angles, st.sampled_from(["x=forward,y=left,z=up", "x=up,y=left,z=back", "x=left,y=back,z=up",
                                "x=right,y=down,z=forward"]))
def test_heading_through_a_mounted_chip(heading, spec):
    model = EarthFieldModel(lambda t: heading, mounting=parse_orientation(spec))
    pipeline = CompassHeading(orientation=spec)
    assert abs_angle_error(pipeline.magnetic(model.field_at(0.0)), heading) < 1e-9


def random_sphere(n, rng):
    d = rng.normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000))
def test_ellipsoid_fit_undoes_hard_and_soft_iron(seed):
    rng = np.random.default_rng(seed)
    soft = np.eye(3) + rng.uniform(-0.15, 0.15, (3, 3))
    soft = (soft + soft.T) / 2
    offset = rng.uniform(-0.3, 0.3, 3)
    true = random_sphere(1500, rng) * 0.46
    raw = true @ soft.T + offset + rng.normal(0, 0.001, true.shape)
    cal = fit_calibration(raw)
    assert cal.method == "ellipsoid" and cal.coverage > 0.95
    assert np.allclose(cal.offset_ga, offset, atol=0.003)
    corrected = cal.apply(raw)
    # Calibrated = (scale) x true field, up to the noise: the shape is a sphere again.
    norms = np.linalg.norm(corrected, axis=1)
    assert norms.std() / norms.mean() < 0.01 and cal.residual_rms < 0.01


def test_outliers_are_rejected():
    rng = np.random.default_rng(3)
    raw = random_sphere(2000, rng) * 0.5 + [0.1, 0, 0]
    raw[:20] *= 3  # a magnet passed by
    cal = fit_calibration(raw)
    assert cal.rejected >= 20 and np.allclose(cal.offset_ga, [0.1, 0, 0], atol=0.005)


def test_planar_rotation_recording_gives_a_heading_correction():
    rng = np.random.default_rng(5)
    headings = rng.uniform(0, 360, 800)
    model = [EarthFieldModel(lambda t, h=h: h, hard_iron_ga=(0.08, -0.05, 0.02),
                             soft_iron=np.diag([1.1, 0.92, 1.0])) for h in headings]
    raw = np.array([m.field_at(0) for m in model])
    cal = fit_calibration(raw)
    assert cal.method == "planar"
    errors = abs_angle_error(CompassHeading(cal).magnetic(raw), headings)
    uncorrected = abs_angle_error(magnetic_heading_deg(raw), headings)
    assert errors.max() < 0.5 and uncorrected.max() > 5


def test_too_little_motion_is_refused():
    with pytest.raises(CalibrationError, match="barely move"):
        fit_calibration(np.random.default_rng(1).normal([0.2, 0.1, -0.4], 0.001, (500, 3)))
    with pytest.raises(CalibrationError, match="at least"):
        fit_calibration(np.zeros((10, 3)))


def test_calibration_json_round_trip(tmp_path):
    rng = np.random.default_rng(2)
    cal = fit_calibration(random_sphere(500, rng) * 0.5 + 0.05, orientation="x=up,y=left,z=back")
    path = tmp_path / "calib" / "compass.json"
    cal.save(path)
    back = CompassCalibration.load(path)
    assert np.allclose(back.offset_ga, cal.offset_ga) and np.allclose(back.soft_iron, cal.soft_iron)
    assert back.orientation == "x=up,y=left,z=back" and back.method == cal.method


def test_declination_turns_magnetic_into_true_heading():
    assert true_heading_deg(3.0, -7.6) == pytest.approx(355.4)
    assert true_heading_deg(350.0, 12.0) == pytest.approx(2.0)
