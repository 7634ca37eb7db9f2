"""Scoring a torch detector on a data set with the runtime's metrics (used while training)."""

from __future__ import annotations

import cv2
import torch

from edge.detection.datasets import DetectionSet
from edge.detection.metrics import table1
from edge.detection.preprocess import letterbox, normalise

from .model import FasterRCNN


@torch.no_grad()
def detect_image(model: FasterRCNN, bgr) -> tuple:
    """Detections (boxes in the image's pixels, scores, labels 1..K) of one BGR image."""
    width, height = model.image_size
    rgb, lb = letterbox(bgr, width, height)
    x = torch.from_numpy(normalise(rgb, model.config.mean, model.config.std))
    d = model(x)[0]
    boxes = lb.to_image(d["boxes"].numpy().astype("float64"), bgr.shape[1], bgr.shape[0])
    return boxes, d["scores"].numpy(), d["labels"].numpy()


def evaluate_model(model: FasterRCNN, dataset: DetectionSet) -> dict:
    was = model.training
    model.eval()
    gts, dets = [], []
    for s in dataset.samples:
        bgr = cv2.imread(str(s.image), cv2.IMREAD_COLOR)
        if bgr is None:
            raise OSError(f"{s.image}: cannot read the image")
        dets.append(detect_image(model, bgr))
        gts.append((s.boxes, s.labels))
    model.train(was)
    return table1(gts, dets, dataset.classes)
