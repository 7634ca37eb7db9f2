"""Tilt compensation (edge/compass/tilt.py): the up direction from the specific force, the motion
taken off, gives the level heading back at any tilt and heading; the estimator's freshness and
refusals; the loop compensates each compass reading while an accelerometer speaks."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from edge.adapters.compass import CompassSample
from edge.angles import angle_diff
from edge.compass.heading import magnetic_heading_deg
from edge.compass.tilt import G_MPS2, TiltEstimator, motion_accel_robot, tilt_deg, up_from_accel
from edge.loop.config import LoopConfig
from edge.loop.events import AccelEvent, CompassEvent
from edge.loop.loop import Loop
from sim.compass_model import tilt_matrix
from tests.test_loop_core import DATUM

INCLINATION = math.radians(49.0)


def tilted(vector_level, roll, pitch):
    """A level-robot-frame vector as the rolled and pitched robot's axes see it (the simulator's rule)."""
    return tilt_matrix(roll, pitch).T @ np.asarray(vector_level, float)


def field_level(heading_deg):
    """The earth's field (gauss) in the level robot frame, for a robot facing ``heading_deg`` magnetic."""
    psi = math.radians(heading_deg)
    h, z = 0.46 * math.cos(INCLINATION), -0.46 * math.sin(INCLINATION)
    return np.array([h * math.cos(psi), h * math.sin(psi), z])


@settings(max_examples=200, deadline=None)
@given(st.floats(0, 360, exclude_max=True), st.floats(-20, 20), st.floats(-20, 20), st.floats(-1, 1),
       st.floats(0, 1.5), st.floats(-35, 35))
def test_the_motion_taken_off_the_tilted_heading_is_the_level_one(heading, roll, pitch, along, speed, yaw_rate):
    motion = motion_accel_robot(along, speed, yaw_rate)
    f = tilted(motion + np.array([0.0, 0.0, G_MPS2]), roll, pitch)
    up = up_from_accel(f, tilted(motion, roll, pitch))
    got = float(magnetic_heading_deg(tilted(field_level(heading), roll, pitch), up))
    assert abs(angle_diff(got, heading)) < 1e-6
    r, p = tilt_deg(up)
    assert r == pytest.approx(roll, abs=1e-6) and p == pytest.approx(pitch, abs=1e-6)


def test_left_in_a_turns_acceleration_reads_as_roll_and_moves_the_heading():
    motion = motion_accel_robot(0.0, 1.2, 35.0)                      # a right turn: 0.73 m/s^2 to the right
    assert motion[1] == pytest.approx(-1.2 * math.radians(35.0))
    f = motion + np.array([0.0, 0.0, G_MPS2])
    r, _ = tilt_deg(up_from_accel(f))
    assert r == pytest.approx(-math.degrees(math.atan2(0.733, G_MPS2)), abs=0.05)     # about 4.3 deg
    wrong = float(magnetic_heading_deg(field_level(0.0), up_from_accel(f)))   # a roll errs most facing north
    assert abs(angle_diff(wrong, 0.0)) > 4.0
    assert abs(angle_diff(float(magnetic_heading_deg(field_level(0.0), up_from_accel(f, motion))), 0.0)) < 1e-9


def test_the_estimator_is_fresh_only_beside_its_samples_and_refuses_what_is_not_gravity():
    est = TiltEstimator(window_s=0.1, fresh_s=0.25)
    assert est.up_at(0.0) is None
    rng = np.random.default_rng(0)
    for k in range(20):
        est.add(k * 0.01, np.array([0.0, 0.0, G_MPS2]) + rng.normal(0, 0.03, 3))
    up = est.up_at(0.2)
    assert up is not None and np.degrees(np.arccos(up[2])) < 0.3
    assert est.up_at(0.5) is None                                   # 0.31 s after the newest sample
    est.add(0.3, [float("nan"), 0.0, 9.8])
    assert est.refused == 1
    for k in range(20):
        est.add(1.0 + k * 0.01, [0.0, 0.0, 1.0])                     # free fall (or a wrong range): not gravity
    assert est.up_at(1.2) is None
    with pytest.raises(ValueError, match="not gravity"):
        up_from_accel([0.0, 0.0, 2.0])


def test_the_loop_compensates_readings_while_the_accelerometer_speaks_and_says_so():
    """A robot standing rolled 8 deg: the level reading errs by several degrees; with the
    accelerometer's samples the loop's reading is the true heading, and its sigma is the
    compensated one; once the samples stop, readings are left as they came."""
    loop = Loop(DATUM, LoopConfig())
    roll, pitch, heading = 8.0, -3.0, 20.0
    field = tilted(field_level(heading), roll, pitch)
    level = float(magnetic_heading_deg(field))
    assert abs(angle_diff(level, heading)) > 3.0
    gravity = tilted([0.0, 0.0, G_MPS2], roll, pitch)
    rng = np.random.default_rng(1)
    for k in range(30):
        t = k / 75.0
        loop.handle(AccelEvent(t, tuple(gravity + rng.normal(0, 0.03, 3))))
        noisy = field + rng.normal(0, 2e-4, 3)                    # a live chip's noise (identical triples: frozen)
        loop.handle(CompassEvent(CompassSample(t + 0.001, float(magnetic_heading_deg(noisy)), 46.0, tuple(noisy))))
    assert loop.counts["compass_tilt_compensated"] == 30
    assert loop.compass_health.state == "ok"
    assert abs(angle_diff(loop.last_compass_magnetic, heading)) < 0.3
    cfg = LoopConfig().compass
    assert loop.compass.compensated_sigma_deg == pytest.approx(math.hypot(cfg.sigma_deg, math.tan(INCLINATION) * 0.5))
    loop.handle(CompassEvent(CompassSample(0.8, level, 46.0, tuple(field))))     # 0.4 s after the last sample
    assert loop.counts["compass_tilt_compensated"] == 30
    assert loop.last_compass_magnetic == pytest.approx(level)


@pytest.mark.parametrize("body, key", [
    ('chip = "mpu6050"\nrate_hz = 75.0', "imu.rate_hz"),
    ('chip = "adxl345"', "imu.chip"),
    ('chip = "mpu6050"\naddress = 0x1E', "imu.address"),
    ('chip = "mpu6050"\norientation = "x=forward,y=forward"', "imu.orientation"),
    ('chip = "mpu6050"\nrange_g = 3.0', "imu.range_g"),
    ('chip = "mpu6050"\nbus = "i2c"', "imu.bus"),
    ('tilt_residual_deg = -1.0', "imu.tilt_residual_deg"),
])
def test_a_bad_accelerometer_configuration_is_one_error_naming_its_key(body, key):
    from edge.loop.config import ConfigError, parse_config

    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        parse_config(f"[imu]\n{body}\n")
    assert parse_config('[imu]\nchip = "mpu6050"\nrate_hz = 50.0\naddress = 0x69\n').imu.fitted


def test_the_live_source_reads_the_emulated_chip_in_the_robots_axes():
    """``edge run``'s accelerometer thread on the emulated bus: a chip mounted z down, x back reads
    gravity up in the robot's axes."""
    import queue
    import threading

    from edge.loop.config import ImuConfig
    from edge.loop.sources import AccelSource

    out: queue.Queue = queue.Queue()
    source = AccelSource(ImuConfig(chip="mpu6050", bus="emulated", orientation="x=back,z=down"), out)
    stop = threading.Event()
    source.start(stop)
    events = [out.get(timeout=2.0) for _ in range(10)]
    stop.set()
    assert all(isinstance(e, AccelEvent) for e in events) and source.error is None
    mean = np.mean([e.mps2 for e in events], axis=0)
    assert mean == pytest.approx([0.0, 0.0, G_MPS2], abs=0.1)
    assert np.all(np.diff([e.t for e in events]) > 0.005)         # paced at 100 Hz, not a busy loop
