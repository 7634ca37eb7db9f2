"""The loop's outputs as one sink: each output epoch's fused fix as NMEA to every NMEA sink and,
with an output session, into the MCAP (fused fix, status, NMEA sent, health transitions), with
the GPS as read and each vision estimate (and, where the driver kept it, the frame with its
detections)."""

from __future__ import annotations

import datetime as dt
import logging
from collections.abc import Callable

from firmware_bridge.nmea.fix import GpsFix
from firmware_bridge.nmea_out.emitter import NmeaEmitter

from ..geodesy import Datum, Plane
from .config import LoopConfig
from .loop import FusedState, HealthEvent
from .outputs import OutputSession, nmea_fix

log = logging.getLogger("edge.health")


class Publisher:
    def __init__(self, cfg: LoopConfig, plane: Plane | Datum, emitter: NmeaEmitter,
                 utc_of: Callable[[float], dt.datetime], ns_of: Callable[[float], int],
                 session: OutputSession | None = None, score_threshold: float = 0.5):
        self.cfg, self.emitter = cfg, emitter
        self.plane = Plane.of(plane)
        self.utc_of, self.ns_of = utc_of, ns_of
        self.session = session
        self.score_threshold = score_threshold
        self.last: FusedState | None = None
        self.last_gps: GpsFix | None = None          # the newest epoch with a fix: GGA quality, altitude

    def gps(self, reading) -> None:
        if reading.fix.has_fix:
            self.last_gps = reading.fix
        if self.session is not None:
            self.session.gps(self.ns_of(reading.t_valid), reading.fix, reading.sigma_m)

    def vision(self, result) -> None:
        if self.session is None:
            return
        ns = self.ns_of(result.t_frame)
        self.session.vision(ns, result.estimates)
        if isinstance(result.jpeg, bytes):
            self.session.frame(ns, result.jpeg, result.detections, self.score_threshold)

    def fused(self, state: FusedState, events: list[HealthEvent], status: dict) -> None:
        fix = nmea_fix(state, self.plane.datum, self.utc_of(state.t), self.cfg.output, self.cfg.gps.uere_m, self.last_gps)
        data = self.emitter.emit(fix)
        for event in events:
            log.info("%s: %s -> %s (%s)", event.sensor, event.old, event.new, event.reason)
            if self.session is not None:
                self.session.health(self.ns_of(event.t), event)
        if self.session is not None:
            ns = self.ns_of(state.t)
            self.session.fused(ns, state, status)
            self.session.nmea(ns, data)
        self.last = state

    def close(self) -> None:
        try:
            self.emitter.close()
        finally:
            if self.session is not None:
                self.session.close()
