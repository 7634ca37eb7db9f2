"""Image -> network input: letterbox to the model's size, RGB, normalised, NCHW float32."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class Letterbox:
    """The image was scaled by ``scale`` and placed at the top-left of the input; boxes in the
    input map back to the image by dividing by ``scale``."""

    scale: float
    width: int          # the scaled image inside the input, px
    height: int

    def to_image(self, boxes: np.ndarray, image_w: int, image_h: int) -> np.ndarray:
        out = boxes / self.scale
        out[..., 0::2] = np.clip(out[..., 0::2], 0, image_w)
        out[..., 1::2] = np.clip(out[..., 1::2], 0, image_h)
        return out


def letterbox(image_bgr: np.ndarray, width: int, height: int) -> tuple[np.ndarray, Letterbox]:
    """The image scaled (aspect kept) into ``width`` x ``height`` at the top-left, the rest
    filled with mid-grey (which the normalisation maps to about 0); returns RGB uint8 (H, W, 3)."""
    h, w = image_bgr.shape[:2]
    scale = min(width / w, height / h)
    nw, nh = min(width, round(w * scale)), min(height, round(h * scale))
    canvas = np.full((height, width, 3), 128, dtype=np.uint8)
    if (nw, nh) == (w, h):
        resized = image_bgr
    else:
        resized = cv2.resize(image_bgr, (nw, nh), interpolation=cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR)
    canvas[:nh, :nw] = resized[..., ::-1]
    return canvas, Letterbox(scale, nw, nh)


def normalise(rgb: np.ndarray, mean, std) -> np.ndarray:
    """(H, W, 3) uint8 RGB -> (1, 3, H, W) float32: (x / 255 - mean) / std per channel."""
    x = rgb.astype(np.float32) / 255.0
    x = (x - np.asarray(mean, np.float32)) / np.asarray(std, np.float32)
    return np.ascontiguousarray(x.transpose(2, 0, 1)[None])
