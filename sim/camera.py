"""The robot's camera: a pinhole model of the paper's Logitech C920 at 320 x 240.

Camera frame (OpenCV): x right, y down, z forward. The camera sits on the robot at
``mount_height_m`` above the ground looking along the robot's heading; ``pitch_deg``
(positive up) and ``roll_deg`` (positive clockwise as seen from behind) jitter as the
wheelchair rolls. Headings are degrees clockwise from true north.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from edge.jsonfile import JsonFile

C920_HFOV_DEG = 70.0


@dataclass(frozen=True)
class Intrinsics(JsonFile):
    width: int = 320
    height: int = 240
    fx: float = 160.0 / math.tan(math.radians(C920_HFOV_DEG / 2))
    fy: float = 160.0 / math.tan(math.radians(C920_HFOV_DEG / 2))
    cx: float = 160.0  # continuous pixel coordinates: pixel (i, j) covers [i, i+1) x [j, j+1)
    cy: float = 120.0
    distortion: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)  # OpenCV k1 k2 p1 p2 k3

    @property
    def hfov_deg(self) -> float:
        return math.degrees(2 * math.atan(self.width / 2 / self.fx))

    @property
    def matrix(self) -> np.ndarray:
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])

    def to_json(self) -> dict:
        return {"model": "pinhole", "camera": "Logitech C920 (simulated), frames stored at 320x240",
                **asdict(self), "hfov_deg": self.hfov_deg, "camera_matrix": self.matrix.tolist()}

    @classmethod
    def from_json(cls, data: dict) -> "Intrinsics":
        return cls(int(data["width"]), int(data["height"]), float(data["fx"]), float(data["fy"]),
                   float(data["cx"]), float(data["cy"]), tuple(data.get("distortion", (0.0,) * 5)))


@dataclass(frozen=True)
class CameraPose:
    """Where the camera is: ENU position (m) and attitude (deg)."""

    east_m: float
    north_m: float
    up_m: float
    heading_deg: float
    pitch_deg: float = 0.0
    roll_deg: float = 0.0

    @property
    def position(self) -> np.ndarray:
        return np.array([self.east_m, self.north_m, self.up_m])

    def rotation(self) -> np.ndarray:
        """Columns: the camera's x (right), y (down), z (forward) axes in ENU."""
        psi, theta, phi = (math.radians(a) for a in (self.heading_deg, self.pitch_deg, self.roll_deg))
        forward = np.array([math.sin(psi) * math.cos(theta), math.cos(psi) * math.cos(theta), math.sin(theta)])
        right0 = np.array([math.cos(psi), -math.sin(psi), 0.0])
        down0 = np.cross(forward, right0)
        right = math.cos(phi) * right0 + math.sin(phi) * down0
        down = np.cross(forward, right)
        return np.column_stack([right, down, forward])


def pixel_rays(intr: Intrinsics) -> np.ndarray:
    """Unit ray directions in the camera frame for every pixel centre, (H*W, 3)."""
    u, v = np.meshgrid(np.arange(intr.width, dtype=np.float64) + 0.5, np.arange(intr.height, dtype=np.float64) + 0.5)
    d = np.stack([(u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, np.ones_like(u)], -1).reshape(-1, 3)
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def project(points_enu: np.ndarray, pose: CameraPose, intr: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates (n, 2) and depth along the optical axis (n,) of ENU points."""
    cam = (np.asarray(points_enu, float) - pose.position) @ pose.rotation()
    z = cam[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        px = np.column_stack([intr.fx * cam[:, 0] / z + intr.cx, intr.fy * cam[:, 1] / z + intr.cy])
    return px, z
