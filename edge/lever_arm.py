"""Where the camera sits on the robot: its lever arm from the robot's reference point.

The reference point is the one edge reports: the GPS antenna's (ENU metres of the loop's plane).
The arm is in the robot frame: ``forward_m`` along the heading, ``left_m`` to its left (metres).
Vision localizes the camera, so a vision pose is moved back by the arm before it enters the
filter, and the filter's pose is moved out by it to make vision's prior; a survey's keyframes
(geotagged by GPS) are moved out by it to be the camera's. Headings: degrees clockwise from
north (true). The simulator's camera rides 0.3 m ahead of its reference (``sim/session.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

SIMULATOR_FORWARD_M = 0.3       # every session `edge simulate session` wrote has its camera here


@dataclass(frozen=True)
class LeverArm:
    forward_m: float = 0.0
    left_m: float = 0.0

    def offset_en(self, heading_deg: float) -> tuple[float, float]:
        """The arm in ENU (east, north metres) for a robot facing ``heading_deg``."""
        h = math.radians(heading_deg)
        return (self.forward_m * math.sin(h) - self.left_m * math.cos(h),
                self.forward_m * math.cos(h) + self.left_m * math.sin(h))

    def camera_from_robot(self, east_m: float, north_m: float, heading_deg: float) -> tuple[float, float]:
        de, dn = self.offset_en(heading_deg)
        return east_m + de, north_m + dn

    def robot_from_camera(self, east_m: float, north_m: float, heading_deg: float) -> tuple[float, float]:
        de, dn = self.offset_en(heading_deg)
        return east_m - de, north_m - dn

    def robot_covariance(self, cov, heading_deg: float) -> np.ndarray:
        """The covariance of (east, north, heading rad) of the robot from the camera's: the
        heading's uncertainty swings the arm (J P J^T)."""
        h = math.radians(heading_deg)
        j = np.eye(3)
        j[0, 2] = -(self.forward_m * math.cos(h) + self.left_m * math.sin(h))
        j[1, 2] = self.forward_m * math.sin(h) - self.left_m * math.cos(h)
        return j @ np.asarray(cov, float) @ j.T

    @property
    def zero(self) -> bool:
        return self.forward_m == 0.0 and self.left_m == 0.0

    def to_json(self) -> dict:
        return {"forward_m": self.forward_m, "left_m": self.left_m}


def session_lever_arm(metadata: dict) -> LeverArm | None:
    """The camera's arm a session recorded (``camera_mount``), or, for a simulated session from
    before that key, the simulator's; None where the session does not say."""
    mount = metadata.get("camera_mount")
    if isinstance(mount, dict):
        values = [mount.get(k, 0.0) for k in ("forward_m", "left_m")]
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and abs(v) <= 10
                   for v in values):
            raise ValueError(f"camera_mount {mount!r}: forward_m and left_m are metres (-10..10)")
        return LeverArm(float(values[0]), float(values[1]))
    if metadata.get("generator") == "edge simulate session":
        return LeverArm(SIMULATOR_FORWARD_M, 0.0)
    return None


def session_camera_height_m(metadata: dict) -> float | None:
    """The camera's height above the ground a session recorded (``camera_height_m``, metres), or
    None where it does not say."""
    h = metadata.get("camera_height_m")
    if h is None:
        return None
    if isinstance(h, bool) or not isinstance(h, (int, float)) or not (math.isfinite(h) and 0.0 < h <= 20.0):
        raise ValueError(f"camera_height_m {h!r}: metres above the ground (0..20)")
    return float(h)
