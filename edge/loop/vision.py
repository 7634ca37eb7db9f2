"""The vision stage: the scheduler's plan for a frame, the localization suite run on it (with
the filter's :class:`~edge.localization.suite.Prior` for the place shortlist and the landmark
association), and each stage's latency.

Stages and what degrading drops (see :mod:`.scheduler`): ``detector``, ``place``,
``geometric`` always; ``edge_cnn`` (the whole-image CNN) is the optional stage skipped first;
then every other frame is left. The paper's methods, when configured, run as stage ``paper``.

Latency: ``measured`` (the robot; replay for load studies) takes each stage's time on this
machine; ``modelled`` (replay's default) takes ``vision.latency_ms`` per stage that ran, so a
result reaches the filter at the same session time, and the scheduler degrades at the same
frames, on any machine. The measured times are kept for the report either way.
"""

from __future__ import annotations

import logging
import time
from collections import defaultdict, deque
from dataclasses import dataclass, field

import cv2
import numpy as np

from ..localization.suite import LocalizationSuite, Prior, find_suite
from ..map.folder import map_holds
from .config import VisionConfig
from .scheduler import LATENCY_HISTORY, SchedulerConfig, VisionScheduler

log = logging.getLogger(__name__)


@dataclass
class VisionResult:
    t_frame: float                 # when the frame was taken (the loop's clock, s)
    latency_s: float               # decode to the last estimate: modelled or measured
    estimates: dict                # method -> Estimate
    detections: object
    stages: dict = field(default_factory=dict)   # stage -> seconds (as used: modelled or measured)
    jpeg: bytes | None = None      # the frame as recorded, where the driver keeps it (replay)


class VisionStage:
    def __init__(self, cfg: VisionConfig, models_dir: str | None = None, latency: str = "measured",
                 map_dir: str | None = None):
        """``map_dir``: the map to localize in (default ``cfg.map``; empty: the suite's own street)."""
        if latency not in ("measured", "modelled"):
            raise ValueError(f"latency must be measured or modelled, not {latency!r}")
        self.config = cfg
        self.latency = latency
        self.on_map = cfg.for_map(map_holds(map_dir or cfg.map, "structure"))
        if self.on_map:
            log.info(self.on_map)
        self.suite = LocalizationSuite(find_suite(models_dir or cfg.models), precision=cfg.precision,
                                       threads=cfg.threads, methods=tuple(dict.fromkeys(cfg.methods)),
                                       map_dir=map_dir or cfg.map or None)
        stages = ["detector", "place", "geometric"]
        if self.suite.structure is not None:
            stages.append("structure")
        if self.suite.edge_cnn is not None:
            stages.append("edge_cnn")
        if any(m in self.suite.methods for m in ("frcnn_ffnn", "cnn", "alexnet")):
            stages.append("paper")
        self.scheduler = VisionScheduler(SchedulerConfig(budget_s=cfg.budget_ms / 1000.0, stages=tuple(stages),
                                                         optional=("edge_cnn", "paper")))
        # each stage's measured latencies (s), the newest LATENCY_HISTORY: a bound for a service that runs for days
        self.measured: dict[str, deque] = defaultdict(lambda: deque(maxlen=LATENCY_HISTORY))
        self.frames_seen = 0

    @property
    def datum(self):
        return self.suite.datum

    @property
    def footprint(self):
        return self.suite.footprint

    def process(self, frame: np.ndarray | bytes, t_frame: float, prior: Prior | None = None,
                compass_deg: float | None = None) -> VisionResult | None:
        """Run the planned stages on one frame (a BGR image or JPEG bytes); None where the
        scheduler leaves the frame. ``compass_deg``: the newest magnetic heading (``edge_compass``)."""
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
        total = time.perf_counter() - start
        timings["decode"] = decode
        for stage, seconds in timings.items():
            self.measured[stage].append(seconds)
        self.measured["total"].append(total)
        if self.latency == "modelled":
            timings = {s: self.config.latency_ms.get(s, 0.0) / 1000.0 for s in timings}
            total = sum(timings.values())
        self.scheduler.record(timings)
        return VisionResult(t_frame, total, result.estimates, result.detections, timings,
                            frame if isinstance(frame, bytes) else None)

    def measured_report(self) -> dict:
        """Each stage's measured latency on this machine (ms): median, 95th percentile, maximum."""
        return {s: {"median_ms": 1e3 * float(np.median(v)), "p95_ms": 1e3 * float(np.percentile(v, 95)),
                    "max_ms": 1e3 * float(np.max(v)), "frames": len(v)} for s, v in sorted(self.measured.items()) if v}
