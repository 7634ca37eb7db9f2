"""The vision stage: the scheduler's plan for a frame, the localization suite run on it (with
the filter's position as the place recognizer's shortlist), and each stage's latency.

Stages and what degrading drops (see :mod:`.scheduler`): ``detector``, ``place``,
``geometric`` always; ``edge_cnn`` (the whole-image CNN) is the optional stage skipped first;
then every other frame is left. The paper's methods, when configured, run as stage ``paper``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from ..localization.suite import LocalizationSuite, find_suite
from .config import VisionConfig
from .scheduler import SchedulerConfig, VisionScheduler


@dataclass
class VisionResult:
    t_frame: float                 # when the frame was taken (the loop's clock, s)
    latency_s: float               # decode to the last estimate
    estimates: dict                # method -> Estimate
    detections: object
    stages: dict = field(default_factory=dict)   # stage -> seconds


class VisionStage:
    def __init__(self, cfg: VisionConfig, models_dir: str | None = None):
        self.config = cfg
        self.suite = LocalizationSuite(find_suite(models_dir or cfg.models), precision=cfg.precision,
                                       threads=cfg.threads, methods=tuple(dict.fromkeys(cfg.methods)))
        stages = ["detector", "place", "geometric"]
        if self.suite.edge_cnn is not None:
            stages.append("edge_cnn")
        if any(m in self.suite.methods for m in ("frcnn_ffnn", "cnn", "alexnet")):
            stages.append("paper")
        self.scheduler = VisionScheduler(SchedulerConfig(budget_s=cfg.budget_ms / 1000.0, stages=tuple(stages),
                                                         optional=("edge_cnn", "paper")))
        self.frames_seen = 0

    @property
    def datum(self):
        return self.suite.datum

    def process(self, frame: np.ndarray | bytes, t_frame: float, prior=None, compass_deg: float | None = None
                ) -> VisionResult | None:
        """Run the planned stages on one frame (a BGR image or JPEG bytes); None where the
        scheduler leaves the frame."""
        index = self.frames_seen
        self.frames_seen += 1
        plan = self.scheduler.plan(index)
        if plan is None:
            return None
        start = time.perf_counter()
        image = cv2.imdecode(np.frombuffer(frame, np.uint8), cv2.IMREAD_COLOR) if isinstance(frame, bytes) else frame
        if image is None:
            raise ValueError("a camera frame that does not decode")
        decode = time.perf_counter() - start
        skip = {s for s in ("edge_cnn", "paper") if s not in plan}
        timings: dict = {}
        result = self.suite.localize(image, compass_deg=compass_deg, prior=prior, skip=skip, timings=timings)
        latency = time.perf_counter() - start
        timings["decode"] = decode
        self.scheduler.record(timings)
        return VisionResult(t_frame, latency, result.estimates, result.detections, timings)
