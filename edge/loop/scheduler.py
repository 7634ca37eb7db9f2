"""The vision scheduler: always the newest frame, never a queue, a frame budget, and a
documented order of degradation when frames overrun it.

Levels (``level``):
0. every frame, every configured stage;
1. every frame, the optional stages (the whole-image CNN) skipped;
2. every other frame, without the optional stages.

A frame whose vision work overran ``budget_s`` is a deadline miss (counted) and moves the
level one step down at once; the level steps back up after ``recover_frames`` frames in a row
that took at most ``headroom`` of the budget (a probe: the stages it skipped may have become
faster, and a probe that overruns costs one miss and steps down again). Per-stage latencies
are kept for the report.
"""

from __future__ import annotations

import threading
from collections import Counter, defaultdict, deque
from dataclasses import dataclass, field

import numpy as np

LATENCY_HISTORY = 20000    # latencies kept per stage (the newest; hours of frames at 2 Hz)


class LatestFrame:
    """A one-frame slot between the camera thread and the vision thread: ``put`` replaces
    what is there (counted as dropped if it was never taken), ``take`` empties it."""

    def __init__(self):
        self._lock = threading.Lock()
        self._item = None
        self.dropped = 0
        self.last_t: float | None = None      # the newest frame's time (the camera is alive)

    def put(self, frame, t: float) -> None:
        with self._lock:
            if self._item is not None:
                self.dropped += 1
            self._item = (frame, t)
            self.last_t = t

    def take(self):
        with self._lock:
            item, self._item = self._item, None
            return item


@dataclass
class SchedulerConfig:
    budget_s: float = 0.100
    stages: tuple[str, ...] = ("detector", "place", "geometric", "edge_cnn")
    optional: tuple[str, ...] = ("edge_cnn",)       # skipped first
    recover_frames: int = 20
    headroom: float = 0.7


@dataclass
class VisionScheduler:
    config: SchedulerConfig = field(default_factory=SchedulerConfig)

    def __post_init__(self):
        self.level = 0
        self.misses = 0
        self.frames = 0
        self.skipped = 0
        self._good = 0
        self.latencies: dict[str, deque] = defaultdict(lambda: deque(maxlen=LATENCY_HISTORY))   # s, the newest
        self.level_frames: Counter = Counter()

    def plan(self, frame_index: int) -> tuple[str, ...] | None:
        """The stages to run on this frame, or None to leave it (level 2, odd frames)."""
        self.level_frames[self.level] += 1
        if self.level >= 2 and frame_index % 2:
            self.skipped += 1
            return None
        return self._stages(self.level)

    def _stages(self, level: int) -> tuple[str, ...]:
        c = self.config
        return c.stages if level == 0 else tuple(s for s in c.stages if s not in c.optional)

    def record(self, latencies_s: dict[str, float]) -> None:
        """After a frame: each stage's latency (s). Updates the level and the counts."""
        self.frames += 1
        for stage, dt in latencies_s.items():
            self.latencies[stage].append(dt)
        total = sum(latencies_s.values())
        if total > self.config.budget_s:
            self.misses += 1
            self._good = 0
            self.level = min(self.level + 1, 2)
            return
        if self.level == 0:
            return
        if total <= self.config.headroom * self.config.budget_s:
            self._good += 1
            if self._good >= self.config.recover_frames:
                self.level -= 1                     # a probe: a miss sends it back at once
                self._good = 0
        else:
            self._good = 0

    def report(self) -> dict:
        """Frames, deadline misses, frames left at level 2, frames per level, and each stage's
        median, 95th percentile and maximum latency (ms)."""
        stages = {s: {"median_ms": 1e3 * float(np.median(v)), "p95_ms": 1e3 * float(np.percentile(v, 95)),
                      "max_ms": 1e3 * float(np.max(v)), "frames": len(v)} for s, v in self.latencies.items() if v}
        return {"frames": self.frames, "deadline_misses": self.misses, "skipped_frames": self.skipped,
                "frames_per_level": dict(self.level_frames), "stages": stages}
