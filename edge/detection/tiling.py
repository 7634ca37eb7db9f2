"""Tiled inference for small objects: the detector runs on the whole image and on an n x n grid
of overlapping crops, each letterboxed to the model's input like a whole image (so a crop of
0.6 of the width is seen 1.67 times larger); a box that a crop edge inside the image cuts is
dropped (its object is whole in a neighbouring crop or the whole image), and all boxes are
merged by NMS within each class. Slicing-aided inference (Akyon et al., SAHI, ICIP 2022).
Costs 1 + n^2 detector passes a frame."""

from __future__ import annotations

import numpy as np

from .postprocess import class_nms

CUT_MARGIN_PX = 2.0
"""A crop's box within this many pixels of a crop edge inside the image counts as cut."""


def windows(width: int, height: int, n: int, fraction: float) -> list[tuple[int, int, int, int]]:
    """The n x n crops (x0, y0, x1, y1) in image pixels, each ``fraction`` of the image's
    width and height, spread evenly from one corner to the other (n = 2 with 0.6: the four
    corners, overlapping by a fifth of the image)."""
    if n < 2:
        return []
    if not 0.0 < fraction < 1.0:
        raise ValueError(f"tile fraction must be between 0 and 1, not {fraction}")
    cw, ch = max(int(round(width * fraction)), 1), max(int(round(height * fraction)), 1)
    xs = np.linspace(0, width - cw, n).round().astype(int)
    ys = np.linspace(0, height - ch, n).round().astype(int)
    return [(int(x), int(y), int(x) + cw, int(y) + ch) for y in ys for x in xs]


def uncut(boxes: np.ndarray, window: tuple[int, int, int, int], width: int, height: int,
          margin_px: float = CUT_MARGIN_PX) -> np.ndarray:
    """Which of a crop's boxes (image pixels) keep clear of the crop's inner edges (those not
    on the image's border)."""
    x0, y0, x1, y1 = window
    ok = np.ones(len(boxes), bool)
    if x0 > 0:
        ok &= boxes[:, 0] > x0 + margin_px
    if y0 > 0:
        ok &= boxes[:, 1] > y0 + margin_px
    if x1 < width:
        ok &= boxes[:, 2] < x1 - margin_px
    if y1 < height:
        ok &= boxes[:, 3] < y1 - margin_px
    return ok


def detect_tiled(detect, image: np.ndarray, n: int, fraction: float, nms_threshold: float,
                 max_detections: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``detect(image) -> (boxes, scores, labels)`` in that image's pixels, run on the whole
    image and its crops; the merged boxes (D, 4) in image pixels, scores, labels, in
    decreasing score."""
    h, w = image.shape[:2]
    b, s, lab = detect(image)
    boxes, scores, labels = [b], [s], [lab]
    for win in windows(w, h, n, fraction):
        x0, y0, x1, y1 = win
        b, s, lab = detect(np.ascontiguousarray(image[y0:y1, x0:x1]))
        b = b + np.array([x0, y0, x0, y0], b.dtype)
        keep = uncut(b, win, w, h)
        boxes.append(b[keep])
        scores.append(s[keep])
        labels.append(lab[keep])
    return class_nms(np.concatenate(boxes).reshape(-1, 4), np.concatenate(scores), np.concatenate(labels),
                     nms_threshold, max_detections)
