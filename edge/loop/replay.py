"""``edge replay``: a recorded session through the loop's own code.

The session's clock is the loop's clock. Sensor events are handled in time order; vision takes
the newest frame whenever it is free and its rate allows, and its result reaches the filter
when the work would have finished on the robot: the frame's time plus the latency measured on
this machine (so the filter never waits for vision, and a slow stage costs what it would cost
live). Output epochs run at ``output.rate_hz``. ``speed`` paces the replay against the wall
clock (1.0: real time); None runs as fast as the machine allows, with the same results.
"""

from __future__ import annotations

import datetime as dt
import heapq
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from firmware_bridge.nmea_out.emitter import NmeaEmitter

from ..geodesy import Datum, geodetic_to_enu
from ..session.reader import SessionReader
from .config import LoopConfig
from .core import FusionCore
from .outputs import OutputSession
from .playback import merged, session_start_ns
from .publisher import Publisher
from .vision import VisionStage


@dataclass
class Trace:
    """What the replay saw and did, for the report. Times: s from the session start; ENU
    metres of the vision suite's datum; headings true degrees."""

    fused: list = field(default_factory=list)      # (t, e, n, heading, sigma, heading_sigma, gps, compass, mode)
    gps: list = field(default_factory=list)        # (t_valid, e, n, course or nan, hdop)
    vision: dict = field(default_factory=dict)     # method -> [(t_frame, e, n, heading, sigma)]
    latencies: list = field(default_factory=list)  # per processed frame: total seconds
    frames: int = 0
    frames_taken: int = 0
    duration_s: float = 0.0
    wall_s: float = 0.0


@dataclass
class ReplayRun:
    trace: Trace
    core: FusionCore
    vision: VisionStage
    datum: Datum
    metadata: dict
    session: str
    emitter_stats: dict
    reference: tuple | None = field(default=None, repr=False)   # (truth, spans): report.reference fills it


def _progress(t, duration, wall, core, stream=sys.stderr):
    rate = t / wall if wall > 0 else 0.0
    print(f"  {t:6.0f}/{duration:.0f} s  {rate:4.1f}x real time  gps {core.gps_health.state:8s} "
          f"compass {core.compass_health.state:9s}", file=stream, flush=True)


def replay_session(path: str | Path, cfg: LoopConfig | None = None, models_dir: str | None = None,
                   speed: float | None = None, out_mcap: str | Path | None = None, progress: bool = True,
                   vision: VisionStage | None = None) -> ReplayRun:
    cfg = cfg or LoopConfig()
    if speed is not None and speed <= 0:
        raise ValueError("--speed must be positive")
    reader = SessionReader(path)
    meta = reader.metadata
    t0_ns = session_start_ns(reader)
    duration = float(meta.get("duration_s") or reader.info()["duration_s"])
    vision = vision or VisionStage(cfg.vision, models_dir)
    datum = vision.datum
    core = FusionCore(datum, cfg)
    emitter = NmeaEmitter([], sentences=tuple(cfg.output.sentences), talker=cfg.output.talker,
                          rate_hz=cfg.output.rate_hz)
    out = None
    if out_mcap is not None:
        out = OutputSession(out_mcap, {"source_session": str(path), "generator": "edge replay",
                                       "config": cfg.to_json(), "datum": datum.__dict__}, datum)

    def ns_of(t: float) -> int:
        return t0_ns + int(round(t * 1e9))

    def utc_of(t: float) -> dt.datetime:
        return dt.datetime.fromtimestamp(ns_of(t) / 1e9, dt.UTC)

    pub = Publisher(core, cfg, emitter, utc_of, ns_of, out)
    trace = Trace(duration_s=duration)
    period = 1.0 / cfg.output.rate_hz
    min_gap = 1.0 / cfg.vision.max_rate_hz
    next_out = period
    latest = None                    # (t, jpeg): the newest frame not taken
    free_at = next_start = 0.0
    pending: list = []               # heap of (t_done, seq, VisionResult, jpeg)
    seq = 0
    compass_true = None
    wall0 = time.perf_counter()
    next_progress = 30.0

    def start_vision(ts: float) -> None:
        nonlocal latest, free_at, next_start, seq
        t_frame, jpeg = latest
        latest = None
        magnetic = None if compass_true is None else (compass_true - cfg.compass.declination_deg) % 360.0
        result = vision.process(jpeg, t_frame, prior=core.prior(), compass_deg=magnetic)
        next_start = ts + min_gap
        if result is None:
            free_at = ts
            return
        trace.frames_taken += 1
        trace.latencies.append(result.latency_s)
        free_at = ts + result.latency_s
        heapq.heappush(pending, (free_at, seq, result, jpeg))
        seq += 1

    def deliver(result, jpeg) -> None:
        for method, est in result.estimates.items():
            trace.vision.setdefault(method, []).append((result.t_frame, est.east_m, est.north_m, est.heading_deg,
                                                        est.sigma_m if est.sigma_m is not None else float("nan")))
        core.on_vision(result.t_frame, result.estimates.get(cfg.vision.fuse))
        if out is not None:
            out.vision(ns_of(result.t_frame), result.estimates)
            out.frame(ns_of(result.t_frame), jpeg, result.detections, vision.suite.score_threshold)

    def publish(t: float) -> None:
        s = pub.publish(t, {"vision_level": vision.scheduler.level})
        trace.fused.append((t, s.east_m, s.north_m, s.heading_deg, s.sigma_m, s.heading_sigma_deg, s.gps_state,
                            s.compass_state, s.mode) if s.initialised else
                           (t, float("nan"), float("nan"), float("nan"), float("nan"), float("nan"), s.gps_state,
                            s.compass_state, s.mode))

    def run_until(t: float) -> None:
        """Everything due before an event at ``t``: vision starts and results, output epochs."""
        nonlocal next_out
        while True:
            candidates = []
            if latest is not None:
                candidates.append((max(latest[0], free_at, next_start), 0))
            if pending:
                candidates.append((pending[0][0], 1))
            candidates.append((next_out, 2))
            when, kind = min(candidates)
            if when > t:
                return
            if kind == 0:
                start_vision(when)
            elif kind == 1:
                _, _, result, jpeg = heapq.heappop(pending)
                deliver(result, jpeg)
            else:
                publish(next_out)
                next_out += period

    for ev in merged(reader, t0_ns, declination_deg=cfg.compass.declination_deg):
        if ev.t > duration + 1.0:
            break
        run_until(ev.t)
        if speed is not None:
            lag = wall0 + ev.t / speed - time.perf_counter()
            if lag > 0:
                time.sleep(lag)
        if ev.kind == "gps":
            fix = ev.data
            core.on_gps(ev.t, fix)
            t_valid = (fix.t_mono if fix.t_mono is not None else ev.t) - cfg.gps.latency_s
            pub.gps_input(t_valid, fix)
            if fix.has_fix:
                e, n, _ = geodetic_to_enu(fix.lat_deg, fix.lon_deg, datum.alt_m, datum)
                moving = fix.speed_mps is not None and fix.speed_mps >= cfg.gps.min_speed_mps
                trace.gps.append((t_valid, float(e), float(n),
                                  fix.course_deg if fix.course_deg is not None and moving else float("nan"),
                                  fix.hdop if fix.hdop is not None else float("nan")))
        elif ev.kind == "gga":
            if cfg.gps.early_gga:
                core.on_gga(ev.t, ev.data)
        elif ev.kind == "compass":
            compass_true, field_ut = ev.data
            core.on_compass(ev.t, compass_true, field_ut)
        else:
            trace.frames += 1
            latest = (ev.t, ev.data)         # a frame never taken is simply replaced (frames - frames_taken)
        if progress and ev.t >= next_progress:
            _progress(ev.t, duration, time.perf_counter() - wall0, core)
            next_progress += 30.0
    run_until(duration)
    while pending:
        _, _, result, jpeg = heapq.heappop(pending)
        deliver(result, jpeg)
    trace.wall_s = time.perf_counter() - wall0
    if out is not None:
        out.close()
    return ReplayRun(trace, core, vision, datum, meta, str(path), dict(emitter.stats.__dict__))
