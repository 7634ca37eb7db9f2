"""The detector graph's outputs -> detections: decode class-specific deltas against the
proposals, clip, threshold, NMS within each class, keep the best. numpy; mirrors the training
code's post-processing exactly (the parity test holds them to 1e-3 px)."""

from __future__ import annotations

import math

import numpy as np

DW_CLAMP = math.log(1000.0 / 16)


def decode(deltas: np.ndarray, rois: np.ndarray, weights=(10.0, 10.0, 5.0, 5.0)) -> np.ndarray:
    """(N, K, 4) boxes from deltas (N, 4K) against rois (N, 4), x1 y1 x2 y2 px."""
    wx, wy, ww, wh = weights
    n = rois.shape[0]
    d = deltas.reshape(n, -1, 4).astype(np.float32)
    rw = (rois[:, 2] - rois[:, 0])[:, None]
    rh = (rois[:, 3] - rois[:, 1])[:, None]
    rx = rois[:, 0][:, None] + 0.5 * rw
    ry = rois[:, 1][:, None] + 0.5 * rh
    cx = d[..., 0] / wx * rw + rx
    cy = d[..., 1] / wy * rh + ry
    w = np.exp(np.minimum(d[..., 2] / ww, DW_CLAMP)) * rw
    h = np.exp(np.minimum(d[..., 3] / wh, DW_CLAMP)) * rh
    return np.stack((cx - 0.5 * w, cy - 0.5 * h, cx + 0.5 * w, cy + 0.5 * h), axis=-1)


def nms(boxes: np.ndarray, scores: np.ndarray, iou_threshold: float) -> np.ndarray:
    """Greedy NMS: indices kept, in decreasing score; suppressed when IoU > threshold."""
    order = np.argsort(-scores, kind="stable")
    x1, y1, x2, y2 = (boxes[:, k] for k in range(4))
    area = np.clip(x2 - x1, 0, None) * np.clip(y2 - y1, 0, None)
    keep = []
    while order.size:
        i = order[0]
        keep.append(i)
        rest = order[1:]
        iw = np.clip(np.minimum(x2[i], x2[rest]) - np.maximum(x1[i], x1[rest]), 0, None)
        ih = np.clip(np.minimum(y2[i], y2[rest]) - np.maximum(y1[i], y1[rest]), 0, None)
        inter = iw * ih
        union = area[i] + area[rest] - inter
        iou = np.where(union > 0, inter / np.where(union > 0, union, 1), 0)
        order = rest[iou <= iou_threshold]
    return np.asarray(keep, dtype=np.int64)


def postprocess(rois: np.ndarray, probs: np.ndarray, deltas: np.ndarray, width: int, height: int, *,
                score_threshold: float = 0.05, nms_threshold: float = 0.5, max_detections: int = 100,
                weights=(10.0, 10.0, 5.0, 5.0)) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Boxes (D, 4) in input px, scores (D,), labels (D,) 1..K, in decreasing score."""
    k = probs.shape[1] - 1
    boxes = decode(deltas, rois, weights)
    boxes[..., 0::2] = np.clip(boxes[..., 0::2], 0, width)
    boxes[..., 1::2] = np.clip(boxes[..., 1::2], 0, height)
    scores = probs[:, 1:]
    labels = np.broadcast_to(np.arange(1, k + 1), scores.shape)
    boxes, scores, labels = boxes.reshape(-1, 4), scores.reshape(-1), labels.reshape(-1)
    wh = boxes[:, 2:] - boxes[:, :2]
    ok = (scores > score_threshold) & (wh > 1e-2).all(axis=1)
    return class_nms(boxes[ok], scores[ok], labels[ok], nms_threshold, max_detections)


def class_nms(boxes: np.ndarray, scores: np.ndarray, labels: np.ndarray, nms_threshold: float,
              max_detections: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """NMS within each class, then the ``max_detections`` best: boxes (D, 4), scores (D,),
    labels (D,), in decreasing score (ties in index order)."""
    kept = [np.nonzero(labels == c)[0][nms(boxes[labels == c], scores[labels == c], nms_threshold)]
            for c in np.unique(labels)]
    idx = np.sort(np.concatenate(kept)) if kept else np.zeros(0, np.int64)
    idx = idx[np.argsort(-scores[idx], kind="stable")][:max_detections]
    return boxes[idx], scores[idx], labels[idx].astype(np.int64)
