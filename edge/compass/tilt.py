"""Tilt compensation from an accelerometer: the platform's up direction from the specific force
it measures, with the platform's own acceleration taken off.

Robot frame x forward, y left, z up (the compass's). An accelerometer measures the specific
force f = a - g (m/s^2): at rest on a level robot (0, 0, +9.81). Driving, a is the speed's
change along the track and the centripetal v * omega across it (a right turn, yaw rate clockwise
positive, accelerates to the right: -y). Left in, 0.4 m/s^2 of braking reads as 2.3 deg of pitch
and a 0.7 m/s^2 turn as 4 deg of roll, which at 49 deg inclination move a heading by up to 1.15
times as much; taken off (to the filter's accuracy of speed and yaw rate), the up direction is
the compass's horizontal plane (:func:`edge.compass.heading.magnetic_heading_deg`).
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

G_MPS2 = 9.80665


def motion_accel_robot(accel_mps2: float, speed_mps: float, yaw_rate_dps: float) -> np.ndarray:
    """The platform's own acceleration in the (level) robot frame (m/s^2): ``accel_mps2`` along
    the track, the centripetal ``speed_mps`` x yaw rate (deg/s, clockwise positive) across it."""
    return np.array([accel_mps2, -speed_mps * math.radians(yaw_rate_dps), 0.0])


def up_from_accel(specific_force_robot, motion_accel=None) -> np.ndarray:
    """The robot's up direction (a unit vector, robot frame) from the specific force (m/s^2) and
    the platform's own acceleration (m/s^2, robot frame; None: at rest)."""
    f = np.asarray(specific_force_robot, float)
    up = f if motion_accel is None else f - np.asarray(motion_accel, float)
    norm = float(np.linalg.norm(up))
    if not norm > 0.5 * G_MPS2:
        raise ValueError(f"specific force {norm:.2f} m/s^2 after the motion taken off: not gravity (free fall, "
                         "a wrong range or a wrong motion)")
    return up / norm


def tilt_deg(up_robot) -> tuple[float, float]:
    """(roll, pitch) in degrees of an up direction (robot frame): roll right side down, pitch nose
    up (a robot pitched nose up sees up lean forward, +x)."""
    x, y, z = (float(v) for v in up_robot)
    return math.degrees(math.atan2(y, z)), math.degrees(math.atan2(x, math.hypot(y, z)))


class TiltEstimator:
    """The up direction from accelerometer samples, averaged over ``window_s`` (white noise out;
    a wheelchair's roll and pitch change over seconds), the motion's acceleration taken off with
    the newest :meth:`motion`; fresh for ``fresh_s`` after the newest sample."""

    def __init__(self, window_s: float = 0.1, fresh_s: float = 0.25):
        self.window_s, self.fresh_s = window_s, fresh_s
        self._samples: deque = deque()            # (t, f (3,))
        self._motion = np.zeros(3)
        self._speed: tuple[float, float] | None = None     # (t, speed) of the last motion update
        self._accel_mps2 = 0.0
        self.samples = 0
        self.refused = 0

    def motion(self, t: float, speed_mps: float, yaw_rate_dps: float) -> None:
        """The filter's speed (m/s) and yaw rate (deg/s, clockwise) at ``t`` (s): the along-track
        acceleration is the speed's change since the last call (at least 0.2 s before), smoothed."""
        if self._speed is not None and t - self._speed[0] >= 0.2:
            rate = (speed_mps - self._speed[1]) / (t - self._speed[0])
            self._accel_mps2 += 0.5 * (max(min(rate, 3.0), -3.0) - self._accel_mps2)
            self._speed = (t, speed_mps)
        elif self._speed is None:
            self._speed = (t, speed_mps)
        self._motion = motion_accel_robot(self._accel_mps2, speed_mps, yaw_rate_dps)

    def add(self, t: float, specific_force_robot) -> None:
        f = np.asarray(specific_force_robot, float)
        if f.shape != (3,) or not np.all(np.isfinite(f)):
            self.refused += 1
            return
        self._samples.append((t, f))
        self.samples += 1
        while self._samples and self._samples[0][0] < t - self.window_s:
            self._samples.popleft()

    def up_at(self, t: float) -> np.ndarray | None:
        """The up direction at ``t`` (robot frame), or None: no sample within ``fresh_s``, or one
        that is not gravity."""
        if not self._samples or abs(t - self._samples[-1][0]) > self.fresh_s:
            return None
        mean = np.mean([f for _, f in self._samples], axis=0)
        try:
            return up_from_accel(mean, self._motion)
        except ValueError:
            return None
