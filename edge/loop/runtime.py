"""The loop's parts, wired once for both drivers: the vision stage, the loop with its
publisher (NMEA sinks and the output session) as sink, and the clock mappings."""

from __future__ import annotations

import datetime as dt
from collections.abc import Callable
from dataclasses import dataclass

from firmware_bridge.nmea_out.emitter import NmeaEmitter

from ..geodesy import Plane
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

    def close(self) -> None:
        self.publisher.close()


def build_runtime(cfg: LoopConfig, *, ns_of: Callable[[float], int], nmea_sinks=(), mcap: str | None = None,
                  metadata: dict | None = None, vision: VisionStage | None = None, models_dir: str | None = None,
                  latency: str = "measured", wall_clock_utc: bool = False, sinks=()) -> Runtime:
    """``ns_of``: loop time (s) to UNIX nanoseconds. ``wall_clock_utc``: NMEA times from the wall
    clock on the emitter's grid (the robot), else exactly ``ns_of`` (replay). ``sinks``: more loop
    sinks (a replay trace)."""
    vision = vision or VisionStage(cfg.vision, models_dir, latency)
    emitter = NmeaEmitter(list(nmea_sinks), sentences=tuple(cfg.output.sentences), talker=cfg.output.talker,
                          rate_hz=cfg.output.rate_hz)

    def utc_of(t: float) -> dt.datetime:
        if wall_clock_utc:
            return emitter.next_utc(ns_of(t) / 1e9, resolution_s=0.01)
        return dt.datetime.fromtimestamp(ns_of(t) / 1e9, dt.timezone.utc)

    plane = Plane(vision.datum, far_m=cfg.gps.plane_far_m)   # the map's, until a first fix far from it
    session = None
    if mcap:
        session = OutputSession(mcap, {**(metadata or {}), "config": cfg.to_json(),
                                       "datum": vision.datum.__dict__}, plane)
    publisher = Publisher(cfg, plane, emitter, utc_of, ns_of, session, vision.suite.score_threshold)
    loop = Loop(plane, cfg, sinks=(publisher, *sinks), footprint=vision.footprint)
    return Runtime(cfg, vision, loop, emitter, publisher)
