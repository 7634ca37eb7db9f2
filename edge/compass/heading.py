"""Compass heading from a calibrated magnetometer.

Robot frame x forward, y left, z up. The heading is the direction of the robot's
forward axis projected onto the horizontal plane, in degrees clockwise from north,
[0, 360). Without an accelerometer the robot is taken as level. With one, its reading
(specific force, robot frame, any unit; at rest it points up) defines the horizontal
plane: tilt compensation. Magnetic becomes true heading by adding the declination
(east positive; about -7.6 degrees at Koganei, Tokyo).
"""

from __future__ import annotations

import numpy as np

from ..angles import true_from_magnetic_deg, wrap_360
from .calibration import CompassCalibration, identity_calibration


def magnetic_heading_deg(field_robot, up_robot=None):
    """Magnetic heading of the robot from the field in robot axes, shape (3,) or (n, 3).

    Level robot: atan2(m_left, m_forward). With ``up_robot`` (same shape, or (3,)), both
    the field and the forward axis are projected onto the plane normal to it.
    """
    m = np.asarray(field_robot, dtype=float)
    if up_robot is None:
        heading = np.degrees(np.arctan2(m[..., 1], m[..., 0]))
        return wrap_360(heading)
    up = np.broadcast_to(np.asarray(up_robot, dtype=float), m.shape)
    up = up / np.linalg.norm(up, axis=-1, keepdims=True)
    forward = np.broadcast_to(np.array([1.0, 0.0, 0.0]), m.shape)
    forward = forward - np.sum(forward * up, axis=-1, keepdims=True) * up
    norm = np.linalg.norm(forward, axis=-1, keepdims=True)
    if np.any(norm < 1e-6):
        raise ValueError("forward axis is vertical: heading undefined")
    forward = forward / norm
    left = np.cross(up, forward)
    return wrap_360(np.degrees(np.arctan2(np.sum(m * left, axis=-1), np.sum(m * forward, axis=-1))))


def true_heading_deg(magnetic_deg, declination_deg: float):
    """True heading from magnetic heading and declination (east positive): the one rule,
    :func:`edge.angles.true_from_magnetic_deg`."""
    return true_from_magnetic_deg(magnetic_deg, declination_deg)


class CompassHeading:
    """Calibration, mounting and declination together: raw gauss in, headings out."""

    def __init__(self, calibration: CompassCalibration | None = None, declination_deg: float = 0.0,
                 orientation: str | None = None):
        cal = calibration or identity_calibration()
        if orientation is not None:
            cal = CompassCalibration(**{**cal.__dict__, "orientation": orientation})
        self.calibration = cal
        self.mounting = cal.mounting
        self.declination_deg = declination_deg

    def field_robot(self, raw_ga) -> np.ndarray:
        """Calibrated field in robot axes (gauss)."""
        return self.calibration.apply(raw_ga) @ self.mounting.T

    def magnetic(self, raw_ga, accel_robot=None):
        return magnetic_heading_deg(self.field_robot(raw_ga), accel_robot)

    def true(self, raw_ga, accel_robot=None):
        return true_heading_deg(self.magnetic(raw_ga, accel_robot), self.declination_deg)
