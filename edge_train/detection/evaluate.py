"""Scoring a torch detector on a data set with the runtime's metrics (used while training)."""

from __future__ import annotations

import torch

from edge_tools.detection.datasets import DetectionSet
from edge_tools.detection.evaluation import run_detector
from edge_tools.detection.metrics import table1
from edge.detection.preprocess import letterbox, normalise
from edge.detection.runtime import Detections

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


class TorchDetector:
    """A torch model behind the runtime Detector's interface (``classes``, ``detect``), so
    that the runtime's evaluation scores it."""

    def __init__(self, model: FasterRCNN):
        self.model = model
        self.classes = list(model.config.classes)

    def detect(self, bgr) -> Detections:
        return Detections(*detect_image(self.model, bgr), self.classes)


def evaluate_model(model: FasterRCNN, dataset: DetectionSet) -> dict:
    was = model.training
    model.eval()
    try:
        gts, dets, _ = run_detector(TorchDetector(model), dataset)
    finally:
        model.train(was)
    return table1(gts, dets, dataset.classes)
