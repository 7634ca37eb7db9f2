"""``edge replay``'s driver: a recorded session through the loop's own code.

The session's clock is the loop's clock. Sensor events go to ``Loop.handle`` in time order;
vision takes the newest frame whenever it is free and its rate allows, and its result reaches
the loop when the work would have finished on the robot: the frame's time plus the vision
latency, modelled by default (``vision.latency_ms`` per stage that ran: two replays of one
session give the same report on any machine, apart from wall times) or measured on this
machine (``latency="measured"``, for load studies). Output epochs run at ``output.rate_hz``.
``speed`` paces the replay against the wall clock (1.0: real time); None runs as fast as the
machine allows, with the same results. Visual odometry runs on a worker thread, as the robot's
odometry thread runs beside vision: each frame's step starts when the frame is read, a few
frames ahead, and reaches the loop at that frame's place in the stream, so the loop sees the
steps a serial replay would.
"""

from __future__ import annotations

import contextlib
import dataclasses
import heapq
import itertools
import math
import sys
import time
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

from firmware_bridge.nmea.reader import NmeaReader

from ..geodesy import Datum
from ..intrinsics import stated_intrinsics
from ..lever_arm import LeverArm, session_camera_height_m, session_lever_arm
from ..session.reader import SessionReader
from .config import LoopConfig
from .events import FrameEvent, OdometryEvent, VisionEvent
from .loop import FusedState, HealthEvent, Loop
from .playback import merged, session_start_ns
from .runtime import Runtime, build_runtime
from .vision import VisionResult, VisionStage

PROGRESS_EVERY_S = 30.0
ODOMETRY_AHEAD = 4        # frames whose odometry step is under way before the loop takes the first
ODOMETRY_AHEAD_S = 1.0    # ... and at most this much of the stream (s) held back for them


@dataclass(frozen=True)
class TrackPoint:
    """One point of a track: time (s from the session start), ENU metres of the suite's datum,
    true heading (deg; nan where the source gives none), one-sigma per axis (m; nan: unstated)."""

    t: float
    east_m: float
    north_m: float
    heading_deg: float = math.nan
    sigma_m: float = math.nan


@dataclass
class Trace:
    """What the replay saw and did, for the report: a sink of the loop."""

    fused: list[FusedState] = field(default_factory=list)
    gps: list[TrackPoint] = field(default_factory=list)      # heading: course while moving
    gps_hdop: list[float] = field(default_factory=list)
    vision: dict[str, list[TrackPoint]] = field(default_factory=dict)
    latencies: list[float] = field(default_factory=list)     # per processed frame, as applied (s)
    frames: int = 0
    frames_taken: int = 0
    odometry: list[tuple[float, float, float]] = field(default_factory=list)   # (mid time s, speed m/s, sigma)
    frames_off_map: int = 0                                  # frames vision slept through (off the map)
    duration_s: float = 0.0
    wall_s: float = 0.0
    nmea_in: object = None                                   # the GPS stream's NmeaReader (its stats)

    def gps_reading(self, r) -> None:
        if r.position is None:
            return
        course = r.fix.course_deg if r.moving and r.fix.course_deg is not None else math.nan
        self.gps.append(TrackPoint(r.t_valid, r.east_m, r.north_m, course, r.sigma_m))
        self.gps_hdop.append(r.fix.hdop if r.fix.hdop is not None else math.nan)


class _TraceSink:
    """The loop's sink protocol (gps, vision, fused) onto a :class:`Trace`; vision estimates (in
    the map's plane) are put in the loop's, where the two differ, and moved back by the camera's
    lever arm to the robot's reference point (what the truth and the fused fix are of)."""

    def __init__(self, trace: Trace):
        self.trace = trace
        self.plane = None                  # the loop's, once built
        self.arm = LeverArm()

    def gps(self, reading) -> None:
        self.trace.gps_reading(reading)

    def vision(self, result: VisionResult) -> None:
        for method, est in result.estimates.items():
            e, n = (est.east_m, est.north_m) if self.plane is None else self.plane.from_home(est.east_m, est.north_m)
            e, n = self.arm.robot_from_camera(e, n, est.heading_deg)
            self.trace.vision.setdefault(method, []).append(
                TrackPoint(result.t_frame, float(e), float(n), est.heading_deg,
                           est.sigma_m if est.sigma_m is not None else math.nan))

    def fused(self, state: FusedState, events: list[HealthEvent], status: dict) -> None:
        self.trace.fused.append(state)


@dataclass
class ReplayRun:
    trace: Trace
    runtime: Runtime
    metadata: dict
    session: str
    latency: str
    reference: tuple | None = field(default=None, repr=False)   # (truth, spans): report.reference fills it

    @property
    def loop(self) -> Loop:
        return self.runtime.loop

    @property
    def vision(self) -> VisionStage:
        return self.runtime.vision

    @property
    def datum(self) -> Datum:
        """The loop's plane's datum (the map's, unless the drive began far from it)."""
        return self.runtime.loop.datum

    @property
    def config(self) -> LoopConfig:
        return self.runtime.config

    @property
    def emitter_stats(self) -> dict:
        return dict(self.runtime.emitter.stats.__dict__)


def _progress(t, duration, wall, loop: Loop, stream=sys.stderr):
    rate = t / wall if wall > 0 else 0.0
    print(f"  {t:6.0f}/{duration:.0f} s  {rate:4.1f}x real time  gps {loop.gps_health.state:8s} "
          f"compass {loop.compass_health.state:9s}", file=stream, flush=True)


class ReplayDriver:
    """Feeds a session's events to a :class:`Loop`, schedules vision on its frames as the live
    vision thread would (newest frame, ``vision.max_rate_hz``, busy while a frame is worked on),
    and publishes at ``output.rate_hz``."""

    def __init__(self, runtime: Runtime, trace: Trace):
        self.rt, self.trace = runtime, trace
        cfg = runtime.config
        self.period = 1.0 / cfg.output.rate_hz
        self.min_gap = 1.0 / cfg.vision.max_rate_hz
        self.next_out = self.period
        self.latest: FrameEvent | None = None        # the newest frame not taken
        self.free_at = self.next_start = 0.0
        self.pending: list = []                      # heap of (t_done, seq, VisionResult)
        self.seq = 0

    def _start_vision(self, t: float) -> None:
        frame, self.latest = self.latest, None
        loop = self.rt.loop
        if not loop.vision_wanted(frame.t):
            self.trace.frames_off_map += 1         # vision sleeps off the map
            self.next_start = t + self.min_gap
            self.free_at = t
            return
        result = self.rt.vision.process(frame.frame, frame.t, prior=loop.prior(t), compass_deg=loop.last_compass_magnetic)
        self.next_start = t + self.min_gap
        if result is None:
            self.free_at = t
            return
        self.trace.frames_taken += 1
        self.trace.latencies.append(result.latency_s)
        self.free_at = t + result.latency_s
        heapq.heappush(self.pending, (self.free_at, self.seq, result))
        self.seq += 1

    def run_until(self, t: float) -> None:
        """Everything due before an event at ``t``: vision starts and results, output epochs."""
        while True:
            candidates = []
            if self.latest is not None:
                candidates.append((max(self.latest.t, self.free_at, self.next_start), 0))
            if self.pending:
                candidates.append((self.pending[0][0], 1))
            candidates.append((self.next_out, 2))
            when, kind = min(candidates)
            if when > t:
                return
            if kind == 0:
                self._start_vision(when)
            elif kind == 1:
                t_done, _, result = heapq.heappop(self.pending)
                self.rt.loop.handle(VisionEvent(t_done, result))
            else:
                self.rt.loop.publish(self.next_out, {"vision_level": self.rt.vision.scheduler.level})
                self.next_out += self.period

    def feed(self, event, odometry: Future | None = None) -> None:
        """One event; ``odometry``: a frame's odometry step under way (:func:`odometry_ahead`;
        None where odometry is off)."""
        if isinstance(event, FrameEvent):
            self.trace.frames += 1
            self.latest = event              # a frame never taken is simply replaced (frames - frames_taken)
            self.rt.loop.handle(FrameEvent(event.t, None))      # the camera is alive (the loop's watch)
            if self.rt.odometry is not None and odometry is not None:   # every frame: its few ms are not modelled
                self._odometry(event, odometry)
        else:
            self.rt.loop.handle(event)

    def _odometry(self, event: FrameEvent, under_way: Future) -> None:
        try:
            step = under_way.result()
        except ValueError as exc:          # frames its intrinsics do not describe: off, said once
            print(f"edge replay: visual odometry off: {exc}", file=sys.stderr)
            self.rt.loop.counts["odometry_off"] += 1
            self.rt.odometry = None
            return
        if step is not None:
            self.trace.odometry.append((0.5 * (step.t0 + step.t1), step.speed_mps,
                                        self.rt.loop.odometry.sigma_mps(step)))
            self.rt.loop.handle(OdometryEvent(event.t, step))

    def finish(self, duration: float) -> None:
        self.run_until(duration)
        while self.pending:
            t_done, _, result = heapq.heappop(self.pending)
            self.rt.loop.handle(VisionEvent(t_done, result))


def odometry_ahead(events, runtime: Runtime, depth: int = ODOMETRY_AHEAD, span_s: float = ODOMETRY_AHEAD_S):
    """(event, the frame's odometry step under way or None) for each event, in order: frames'
    steps run on one worker thread (in frame order, so the odometry's state is a serial run's),
    up to ``depth`` frames and ``span_s`` seconds of events ahead of the consumer (a stream
    without frames is not held back); none once ``runtime.odometry`` is off. Close it (it is a
    generator) to stop the worker: the steps not begun are dropped."""
    if runtime.odometry is None:
        yield from ((ev, None) for ev in events)
        return
    pool = ThreadPoolExecutor(1, thread_name_prefix="odometry")
    buf: deque = deque()
    frames = 0
    try:
        for ev in events:
            job = None
            if isinstance(ev, FrameEvent) and runtime.odometry is not None:
                job = pool.submit(runtime.odometry.step, ev.frame, ev.t)
                frames += 1
            buf.append((ev, job))
            while buf and (frames > depth or ev.t - buf[0][0].t > span_s):
                item = buf.popleft()
                frames -= item[1] is not None
                yield item
        while buf:
            yield buf.popleft()
        pool.shutdown(wait=True)                 # every step handed out is made
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def replay_session(path: str | Path, cfg: LoopConfig | None = None, models_dir: str | None = None,
                   speed: float | None = None, out_mcap: str | Path | None = None, progress: bool = True,
                   vision: VisionStage | None = None, latency: str | None = None, camera: bool = True) -> ReplayRun:
    """Replay a session through the loop. ``latency``: ``modelled`` or ``measured`` (default: the
    configuration's ``vision.latency``); ``camera=False``: the session's frames are left out (GPS
    and compass only, for sensor studies)."""
    cfg = cfg or LoopConfig()
    if speed is not None and speed <= 0:
        raise ValueError("--speed must be positive")
    latency = latency or cfg.vision.latency
    if vision is not None and vision.latency != latency:
        raise ValueError(f"the vision stage measures latency {vision.latency}, the replay asks for {latency}")
    reader = SessionReader(path)
    meta = reader.metadata
    arm = session_lever_arm(meta)           # where the recording's camera sat: the session knows best
    if arm is not None:
        cfg = dataclasses.replace(cfg, camera=dataclasses.replace(cfg.camera, forward_m=arm.forward_m,
                                                                  left_m=arm.left_m))
    height = session_camera_height_m(meta)  # and how high: visual odometry's scale
    if height is not None:
        cfg = dataclasses.replace(cfg, camera=dataclasses.replace(cfg.camera, height_m=height))
    frames_camera = stated_intrinsics(meta)  # None: the suite's, as vision does
    t0_ns = session_start_ns(reader)
    duration = float(meta.get("duration_s") or reader.info()["duration_s"])
    trace = Trace(duration_s=duration)
    rt = build_runtime(cfg, ns_of=lambda t: t0_ns + int(round(t * 1e9)), mcap=None if out_mcap is None else str(out_mcap),
                       metadata={"source_session": str(path), "generator": "edge replay"}, vision=vision,
                       models_dir=models_dir, latency=latency, sinks=(sink := _TraceSink(trace),),
                       camera=frames_camera)
    sink.plane, sink.arm = rt.loop.plane, rt.loop.arm
    driver = ReplayDriver(rt, trace)
    wall0 = time.perf_counter()
    next_progress = PROGRESS_EVERY_S
    try:
        trace.nmea_in = NmeaReader()
        # the stream is cut before the odometry reads ahead: nothing past the end is read or stepped
        stream = itertools.takewhile(lambda e: e.t <= duration + 1.0,
                                     merged(reader, t0_ns, camera=camera, nmea=trace.nmea_in))
        events = odometry_ahead(stream, rt) if camera else ((ev, None) for ev in stream)
        with contextlib.closing(events):
            for ev, step in events:
                driver.run_until(ev.t)
                if speed is not None:
                    lag = wall0 + ev.t / speed - time.perf_counter()
                    if lag > 0:
                        time.sleep(lag)
                driver.feed(ev, step)
                if progress and ev.t >= next_progress:
                    _progress(ev.t, duration, time.perf_counter() - wall0, rt.loop)
                    next_progress += PROGRESS_EVERY_S
        driver.finish(duration)
    finally:
        trace.wall_s = time.perf_counter() - wall0
        rt.close()
    return ReplayRun(trace, rt, meta, str(path), latency)
