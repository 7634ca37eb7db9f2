"""Camera intrinsics: the pinhole matrix and OpenCV's radial-tangential distortion
(k1, k2, p1, p2, k3) of the frames they describe, in pixels of that frame size.

The pipeline stores and processes 320x240 frames (:func:`edge.frames.to_320x240`: a centre crop
to 4:3, then a scale); :meth:`CameraIntrinsics.for_pipeline` gives the intrinsics of those frames
from a calibration at the camera's own size (distortion is in normalised coordinates, so it is
unchanged by the crop and the scale).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

PIPELINE_SIZE = (320, 240)


@dataclass(frozen=True)
class CameraIntrinsics:
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: tuple = (0.0, 0.0, 0.0, 0.0, 0.0)
    meta: dict = field(default_factory=dict, compare=False)   # how it was found (rms_px, images, board)

    def __post_init__(self):
        vals = (self.fx, self.fy, self.cx, self.cy)
        if self.width <= 0 or self.height <= 0 or not all(math.isfinite(v) for v in vals) \
                or self.fx <= 0 or self.fy <= 0:
            raise ValueError(f"intrinsics {self.width}x{self.height} fx {self.fx} fy {self.fy}: not a camera")
        object.__setattr__(self, "distortion", tuple(float(d) for d in self.distortion))

    @property
    def matrix(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def hfov_deg(self) -> float:
        return math.degrees(2.0 * math.atan(self.width / (2.0 * self.fx)))

    def for_pipeline(self) -> CameraIntrinsics:
        """The intrinsics of this camera's frames after :func:`edge.frames.to_320x240`."""
        w, h = self.width, self.height
        x0 = y0 = 0.0
        cw, ch = w, h
        if w * 3 > h * 4:
            cw = int(round(h * 4 / 3))
            x0 = (w - cw) // 2
        elif w * 3 < h * 4:
            ch = int(round(w * 3 / 4))
            y0 = (h - ch) // 2
        sx, sy = PIPELINE_SIZE[0] / cw, PIPELINE_SIZE[1] / ch
        # cv2.resize with INTER_AREA maps pixel centres: x' + 0.5 = (x + 0.5) * s
        return CameraIntrinsics(PIPELINE_SIZE[0], PIPELINE_SIZE[1], self.fx * sx, self.fy * sy,
                                (self.cx - x0 + 0.5) * sx - 0.5, (self.cy - y0 + 0.5) * sy - 0.5,
                                self.distortion, {**self.meta, "derived": f"from {w}x{h}: centre crop "
                                                  f"{cw}x{ch}, scaled to {PIPELINE_SIZE[0]}x{PIPELINE_SIZE[1]}"})

    def to_json(self) -> dict:
        d = asdict(self)
        meta = d.pop("meta")
        return {"model": "pinhole, OpenCV radial-tangential distortion (k1, k2, p1, p2, k3)", **d,
                "distortion": list(self.distortion), "hfov_deg": round(self.hfov_deg, 3), **meta}

    @classmethod
    def from_json(cls, d: dict) -> CameraIntrinsics:
        try:
            dist = tuple(d.get("distortion") or (0.0,) * 5)
            known = {"model", "width", "height", "fx", "fy", "cx", "cy", "distortion", "hfov_deg", "camera_matrix"}
            return cls(int(d["width"]), int(d["height"]), float(d["fx"]), float(d["fy"]), float(d["cx"]),
                       float(d["cy"]), dist, {k: v for k, v in d.items() if k not in known})
        except (KeyError, TypeError) as exc:
            raise ValueError(f"intrinsics need width, height, fx, fy, cx, cy ({exc})") from None

    @classmethod
    def load(cls, path) -> CameraIntrinsics:
        p = Path(path)
        try:
            return cls.from_json(json.loads(p.read_text()))
        except json.JSONDecodeError as exc:
            raise ValueError(f"{p}: not an intrinsics file ({exc})") from None

    def save(self, path) -> Path:
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps(self.to_json(), indent=1) + "\n")
        return p


STATED_KEYS = ("width", "height", "fx", "fy", "cx", "cy")   # what a session must state to give its intrinsics


def stated_intrinsics(metadata: dict) -> CameraIntrinsics | None:
    """The intrinsics a session's metadata states for its frames (its ``camera`` entry), or None where
    it states none: an imported clip names its camera without them."""
    cam = metadata.get("camera")
    if not isinstance(cam, dict) or not all(k in cam for k in STATED_KEYS):
        return None
    return CameraIntrinsics.from_json(cam)
