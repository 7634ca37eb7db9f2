"""Camera frames in the robot's format: 320 x 240, 4:3."""

from __future__ import annotations

import cv2
import numpy as np


def to_320x240(frame: np.ndarray) -> np.ndarray:
    """Centre-crop to 4:3 and scale to 320 x 240 (area interpolation)."""
    h, w = frame.shape[:2]
    if w * 3 > h * 4:
        cw = int(round(h * 4 / 3))
        x0 = (w - cw) // 2
        frame = frame[:, x0:x0 + cw]
    elif w * 3 < h * 4:
        ch = int(round(w * 3 / 4))
        y0 = (h - ch) // 2
        frame = frame[y0:y0 + ch]
    return cv2.resize(frame, (320, 240), interpolation=cv2.INTER_AREA)
