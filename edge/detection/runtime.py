"""The detector at run time: onnxruntime alone, a model checked against its manifest."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .manifest import entry_for
from .postprocess import postprocess
from .preprocess import letterbox, normalise
from .selection import top_two_per_class
from .tiling import detect_tiled, windows


@dataclass
class Detections:
    """Boxes (D, 4) x1 y1 x2 y2 in the image's pixels, scores (D,), labels (D,) 1..K."""

    boxes: np.ndarray
    scores: np.ndarray
    labels: np.ndarray
    classes: list[str]

    def __len__(self) -> int:
        return len(self.scores)

    def names(self) -> list[str]:
        return [self.classes[int(i) - 1] for i in self.labels]

    def ffnn_input(self) -> np.ndarray:
        """The 72-value input of the paper's localizer (see :mod:`edge.detection.selection`)."""
        return top_two_per_class(self.boxes, self.scores, self.labels, len(self.classes))


class Detector:
    """Loads ``model_path`` after checking its SHA-256 against the manifest beside it (or the
    one given) and runs it. ``threads`` sets onnxruntime's intra-op threads (default: all
    cores, at most 4). ``tiles`` > 1 also runs it on a tiles x tiles grid of crops, each
    ``tile_fraction`` of the image's sides, for small objects (:mod:`edge.detection.tiling`;
    1 + tiles^2 passes a frame)."""

    def __init__(self, model_path, *, threads: int | None = None, manifest: dict | None = None,
                 score_threshold: float | None = None, nms_threshold: float | None = None,
                 max_detections: int | None = None, tiles: int = 1, tile_fraction: float = 0.6):
        import onnxruntime as ort

        self.path = Path(model_path)
        self.entry = entry_for(self.path, manifest)
        missing = [k for k in ("input", "normalisation", "classes") if not self.entry.get(k)]
        if missing:
            raise ValueError(f"{self.path}: its manifest entry lacks {', '.join(missing)}")
        spec = self.entry["input"]
        self.width, self.height = int(spec["width"]), int(spec["height"])
        norm = self.entry["normalisation"]
        self.mean, self.std = norm["mean"], norm["std"]
        self.classes = list(self.entry["classes"])
        post = self.entry.get("postprocess", {})
        self.score_threshold = post.get("score_threshold", 0.05) if score_threshold is None else score_threshold
        self.nms_threshold = post.get("nms_threshold", 0.5) if nms_threshold is None else nms_threshold
        self.max_detections = post.get("max_detections", 100) if max_detections is None else max_detections
        self.weights = tuple(post.get("box_weights", (10.0, 10.0, 5.0, 5.0)))
        if int(tiles) < 1:
            raise ValueError(f"tiles must be 1 (the whole image only) or more, not {tiles}")
        windows(self.width, self.height, int(tiles), tile_fraction)          # refuses a bad fraction now
        self.tiles, self.tile_fraction = int(tiles), float(tile_fraction)
        options = ort.SessionOptions()
        options.intra_op_num_threads = int(threads) if threads else min(os.cpu_count() or 1, 4)
        options.inter_op_num_threads = 1
        options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        self.threads = options.intra_op_num_threads
        self.session = ort.InferenceSession(str(self.path), options, providers=["CPUExecutionProvider"])
        self.input_name = self.session.get_inputs()[0].name

    def preprocess(self, image_bgr: np.ndarray):
        rgb, lb = letterbox(image_bgr, self.width, self.height)
        return normalise(rgb, self.mean, self.std), lb

    def run_graph(self, x: np.ndarray):
        """The raw graph outputs: rois (P, 4), class_probs (P, K+1), box_deltas (P, 4K)."""
        return self.session.run(None, {self.input_name: x})

    def detect(self, image_bgr: np.ndarray) -> Detections:
        if image_bgr is None or image_bgr.ndim != 3 or image_bgr.shape[2] != 3:
            raise ValueError("detect() takes a BGR image (H, W, 3)")
        if self.tiles > 1:
            boxes, scores, labels = detect_tiled(self._detect_whole, image_bgr, self.tiles, self.tile_fraction,
                                                 self.nms_threshold, self.max_detections)
        else:
            boxes, scores, labels = self._detect_whole(image_bgr)
        return Detections(boxes, scores, labels, self.classes)

    def _detect_whole(self, image_bgr: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One pass over the whole of ``image_bgr``: boxes in its pixels, scores, labels."""
        x, lb = self.preprocess(image_bgr)
        rois, probs, deltas = self.run_graph(x)
        boxes, scores, labels = postprocess(rois, probs, deltas, self.width, self.height,
                                            score_threshold=self.score_threshold,
                                            nms_threshold=self.nms_threshold,
                                            max_detections=self.max_detections, weights=self.weights)
        return lb.to_image(boxes.astype(np.float64), image_bgr.shape[1], image_bgr.shape[0]), scores, labels
