"""The loop's parts, wired once for both drivers: the vision stage, the visual odometry, the
loop with its publisher (NMEA sinks and the output session) as sink, and the clock mappings."""

from __future__ import annotations

import datetime as dt
from collections.abc import Callable
from dataclasses import dataclass

from firmware_bridge.nmea_out.clock import NmeaClock
from firmware_bridge.nmea_out.emitter import NmeaEmitter

from ..geodesy import Plane
from ..intrinsics import CameraIntrinsics
from ..odometry.visual import VisualOdometry
from .config import LoopConfig
from .loop import Loop
from .outputs import OutputSession
from .publisher import Publisher
from .vision import VisionStage


@dataclass
class Runtime:
    config: LoopConfig
    vision: VisionStage
    loop: Loop
    emitter: NmeaEmitter
    publisher: Publisher
    clock: NmeaClock
    odometry: VisualOdometry | None = None      # None: off, or the camera's height not known

    def close(self) -> None:
        self.publisher.close()


def nmea_utc_of(clock: NmeaClock, emitter: NmeaEmitter, wall_clock_utc: bool) -> Callable[[float], dt.datetime]:
    """Loop time (s) to the UTC an output epoch carries: ``clock``'s (the receiver's, else the
    host's), on the emitter's 0.01 s grid and strictly increasing where ``wall_clock_utc``; the
    clock's report goes into the emitter's stats."""
    base = [clock.generation]

    def utc_of(t: float) -> dt.datetime:
        unix_s = clock.unix_s(t)
        emitter.stats.time = clock.report()
        if clock.generation != base[0]:           # the receiver's time replaced the host's, or jumped
            base[0] = clock.generation
            emitter.reset_time()
        if wall_clock_utc:
            return emitter.next_utc(unix_s, resolution_s=0.01)
        return dt.datetime.fromtimestamp(unix_s, dt.timezone.utc)

    return utc_of


def build_odometry(cfg: LoopConfig, camera: CameraIntrinsics) -> VisualOdometry | None:
    """The visual odometry of ``cfg`` for frames that ``camera`` describes; None where it is off
    or ``camera.height_m`` is not known (0)."""
    o = cfg.odometry
    if not o.enabled or cfg.camera.height_m <= 0:
        return None
    return VisualOdometry(camera, cfg.camera.height_m, cfg.camera.pitch_deg, max_features=o.max_features,
                          min_points=o.min_points, max_gap_s=o.max_gap_s, max_rms_px=o.max_rms_px,
                          max_speed_mps=o.max_speed_mps)


def build_runtime(cfg: LoopConfig, *, ns_of: Callable[[float], int], nmea_sinks=(), mcap: str | None = None,
                  metadata: dict | None = None, vision: VisionStage | None = None, models_dir: str | None = None,
                  latency: str = "measured", wall_clock_utc: bool = False, sinks=(),
                  nis_history: int | None = None, event_history: int | None = None,
                  camera: CameraIntrinsics | None = None) -> Runtime:
    """``ns_of``: loop time (s) to UNIX nanoseconds (the host's clock live, the session's recorded
    one in replay). NMEA times are the receiver's (:class:`NmeaClock`: loop time plus the offset its
    epochs show), ``ns_of`` only until the receiver has given a time (warned once, counted, and
    ``time_source`` "host" in the status). ``wall_clock_utc``: on the emitter's 0.01 s grid and
    strictly increasing (the robot), else exact (replay). ``sinks``: more loop sinks (a replay
    trace); ``nis_history``, ``event_history``: :class:`~.loop.Loop`'s bounds on its NIS samples
    and health events (None: all);
    ``camera``: the intrinsics of the frames (default: those the vision suite localizes with)."""
    vision = vision or VisionStage(cfg.vision, models_dir, latency)
    emitter = NmeaEmitter(list(nmea_sinks), sentences=tuple(cfg.output.sentences), talker=cfg.output.talker,
                          rate_hz=cfg.output.rate_hz)

    clock = NmeaClock(lambda t: ns_of(t) / 1e9)
    utc_of = nmea_utc_of(clock, emitter, wall_clock_utc)
    plane = Plane(vision.datum, far_m=cfg.gps.plane_far_m)   # the map's, until a first fix far from it
    session = None
    if mcap:
        session = OutputSession(mcap, {**(metadata or {}), "config": cfg.to_json(),
                                       "datum": vision.datum.__dict__}, plane)
    publisher = Publisher(cfg, plane, emitter, utc_of, ns_of, session, vision.suite.score_threshold, clock)
    loop = Loop(plane, cfg, sinks=(publisher, *sinks), footprint=vision.footprint, nis_history=nis_history,
                event_history=event_history)
    return Runtime(cfg, vision, loop, emitter, publisher, clock, build_odometry(cfg, camera or vision.suite.camera))
