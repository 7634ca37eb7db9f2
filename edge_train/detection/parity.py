"""Torch model vs its fp32 ONNX graph in onnxruntime, on the same images."""

from __future__ import annotations

import cv2
import numpy as np

from .evaluate import detect_image


def parity_report(model, detector, images) -> dict:
    """Largest box coordinate (px) and score differences between the torch detections and the
    runtime's, over ``images``; the detections are paired in order (both sort by score), and a
    differing count is reported rather than hidden."""
    max_box, max_score, mismatched, n = 0.0, 0.0, 0, 0
    for path in images:
        bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if bgr is None:
            raise OSError(f"{path}: cannot read the image")
        tb, ts, tl = detect_image(model, bgr)
        d = detector.detect(bgr)
        if len(ts) != len(d.scores) or not np.array_equal(tl, d.labels):
            mismatched += 1
            continue
        n += len(ts)
        if len(ts):
            max_box = max(max_box, float(np.abs(tb - d.boxes).max()))
            max_score = max(max_score, float(np.abs(ts - d.scores).max()))
    return {"images": len(images), "detections": n, "same_detections": mismatched == 0,
            "mismatched_images": mismatched,
            "max_box_px": max_box, "max_score": max_score}
