"""What the paper's FFNN takes from the detector: for each of the K classes, the two highest-
scoring detections as [x, y, w, h] (top-left corner and size, px), zeros where absent:
a vector of K x 2 x 4 (72 for the nine landmarks)."""

from __future__ import annotations

import numpy as np


def top_two_per_class(boxes: np.ndarray, scores: np.ndarray, labels: np.ndarray, num_classes: int,
                      per_class: int = 2) -> np.ndarray:
    """(num_classes * per_class * 4,) float32; ``labels`` are 1..K, ``boxes`` x1 y1 x2 y2 px."""
    out = np.zeros((num_classes, per_class, 4), np.float32)
    boxes, scores, labels = np.asarray(boxes).reshape(-1, 4), np.asarray(scores), np.asarray(labels)
    for k in range(1, num_classes + 1):
        idx = np.nonzero(labels == k)[0]
        idx = idx[np.argsort(-scores[idx], kind="stable")][:per_class]
        for slot, i in enumerate(idx):
            x1, y1, x2, y2 = boxes[i]
            out[k - 1, slot] = (x1, y1, x2 - x1, y2 - y1)
    return out.reshape(-1)
