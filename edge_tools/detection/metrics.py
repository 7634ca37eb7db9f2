"""Average precision per class at IoU thresholds (the paper's Table 1).

Matching follows COCO: within an image and class, detections in decreasing score each take the
unmatched ground-truth box of highest IoU, if that IoU >= the threshold; otherwise they are
false positives. Detections of all images are then ranked by score (stable, image order first).

AP is the area under the interpolated precision-recall curve:
- ``"all-point"`` (the default, Pascal VOC 2010 onward): precision made monotone from the right,
  summed over every recall step;
- ``"coco101"``: the same envelope read at 101 recall points 0, 0.01 .. 1 (pycocotools).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

METHODS = ("all-point", "coco101")


def iou_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N, M) IoU of (N, 4) and (M, 4) x1 y1 x2 y2 boxes; 0 where the union is empty."""
    a = np.asarray(a, np.float64).reshape(-1, 4)
    b = np.asarray(b, np.float64).reshape(-1, 4)
    lt = np.maximum(a[:, None, :2], b[None, :, :2])
    rb = np.minimum(a[:, None, 2:], b[None, :, 2:])
    wh = np.clip(rb - lt, 0, None)
    inter = wh[..., 0] * wh[..., 1]
    area_a = np.prod(np.clip(a[:, 2:] - a[:, :2], 0, None), axis=1)
    area_b = np.prod(np.clip(b[:, 2:] - b[:, :2], 0, None), axis=1)
    union = area_a[:, None] + area_b[None, :] - inter
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(union > 0, inter / union, 0.0)


@dataclass
class ClassCurve:
    """Ranked outcome of one class at one IoU threshold."""

    scores: np.ndarray         # (D,) decreasing
    tp: np.ndarray             # (D,) bool
    n_gt: int

    @property
    def recall(self) -> np.ndarray:
        return np.cumsum(self.tp) / max(self.n_gt, 1)

    @property
    def precision(self) -> np.ndarray:
        tp = np.cumsum(self.tp)
        return tp / np.arange(1, len(self.tp) + 1)

    def ap(self, method: str = "all-point") -> float:
        return average_precision(self.recall, self.precision, method) if self.n_gt else float("nan")


def average_precision(recall: np.ndarray, precision: np.ndarray, method: str = "all-point") -> float:
    """AP from a ranked recall/precision sequence (see the module's docstring)."""
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}")
    if len(recall) == 0:
        return 0.0
    if method == "all-point":
        mrec = np.concatenate(([0.0], recall, [1.0]))
        mpre = np.concatenate(([0.0], precision, [0.0]))
        mpre = np.maximum.accumulate(mpre[::-1])[::-1]
        steps = np.nonzero(mrec[1:] != mrec[:-1])[0]
        return float(np.sum((mrec[steps + 1] - mrec[steps]) * mpre[steps + 1]))
    env = np.maximum.accumulate(np.asarray(precision, np.float64)[::-1])[::-1]
    thresholds = np.linspace(0.0, 1.0, 101)
    idx = np.searchsorted(recall, thresholds, side="left")
    q = np.where(idx < len(env), env[np.minimum(idx, len(env) - 1)], 0.0)
    return float(q.mean())


def match_image(gt_boxes: np.ndarray, det_boxes: np.ndarray, det_scores: np.ndarray,
                threshold: float) -> np.ndarray:
    """True-positive flags (D,) of one image's detections of one class, in decreasing score."""
    order = np.argsort(-det_scores, kind="mergesort")
    ious = iou_matrix(det_boxes[order], gt_boxes)
    taken = np.zeros(len(gt_boxes), bool)
    tp = np.zeros(len(order), bool)
    for d in range(len(order)):
        best, best_iou = -1, min(threshold, 1 - 1e-10)
        for g in range(len(gt_boxes)):
            if taken[g] or ious[d, g] < best_iou:
                continue
            best, best_iou = g, ious[d, g]
        if best >= 0:
            taken[best] = True
            tp[d] = True
    return tp


def class_curves(ground_truth, detections, num_classes: int, threshold: float,
                 max_per_image: int = 100) -> list[ClassCurve]:
    """``ground_truth``: per image (boxes (G, 4), labels (G,) 1..K); ``detections``: per image
    (boxes (D, 4), scores (D,), labels (D,)). One curve per class 1..K."""
    curves = []
    for k in range(1, num_classes + 1):
        scores, tps, n_gt = [], [], 0
        for (gb, gl), (db, ds, dl) in zip(ground_truth, detections):
            g = np.asarray(gb).reshape(-1, 4)[np.asarray(gl) == k]
            sel = np.asarray(dl) == k
            b, s = np.asarray(db).reshape(-1, 4)[sel], np.asarray(ds)[sel]
            order = np.argsort(-s, kind="mergesort")[:max_per_image]
            b, s = b[order], s[order]
            n_gt += len(g)
            tps.append(match_image(g, b, s, threshold))
            scores.append(s)
        s = np.concatenate(scores) if scores else np.zeros(0)
        t = np.concatenate(tps) if tps else np.zeros(0, bool)
        order = np.argsort(-s, kind="mergesort")
        curves.append(ClassCurve(s[order], t[order], n_gt))
    return curves


def table1(ground_truth, detections, classes: list[str], thresholds=(0.5, 0.7),
           method: str = "all-point") -> dict:
    """{"ap50": {class: AP}, "ap70": ..., "map50", "map70"} (keys from the thresholds); means
    are over the classes that have ground truth."""
    out: dict = {}
    for t in thresholds:
        key = f"{round(t * 100):d}"
        curves = class_curves(ground_truth, detections, len(classes), t)
        aps = {c: cu.ap(method) for c, cu in zip(classes, curves)}
        out[f"ap{key}"] = aps
        valid = [v for v in aps.values() if not np.isnan(v)]
        out[f"map{key}"] = float(np.mean(valid)) if valid else float("nan")
    return out
