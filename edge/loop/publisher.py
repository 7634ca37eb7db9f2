"""The loop's outputs as one sink: each output epoch's fused fix as NMEA to every NMEA sink and,
with an output session, into the MCAP (fused fix, status, NMEA sent, health transitions), with
the GPS as read and each vision estimate (and, where the driver kept it, the frame with its
detections).

What it keeps across epochs: the published track (:class:`~.outputs.PublishedTrack`), the one
altitude (:class:`~.outputs.AltitudeFilter`) and the receiver's clock (each GPS epoch's UTC
against its time of validity: :class:`~firmware_bridge.nmea_out.clock.NmeaClock`, which the
runtime's ``utc_of`` reads). Each epoch's status (``/edge/status``) says where its time came from
(``time_source``), how far the published position lies from the filter's (``track_gap_m``),
whether it was reset onto it (``track_reset``) and how often (``track_resets``).
"""

from __future__ import annotations

import datetime as dt
import logging
from collections.abc import Callable

from firmware_bridge.nmea.fix import GpsFix
from firmware_bridge.nmea_out.clock import NmeaClock
from firmware_bridge.nmea_out.emitter import NmeaEmitter

from ..geodesy import Datum, Plane
from .config import LoopConfig
from .loop import FusedState, HealthEvent
from .outputs import AltitudeFilter, OutputSession, PublishedTrack, nmea_fix

log = logging.getLogger("edge.health")


class Publisher:
    def __init__(self, cfg: LoopConfig, plane: Plane | Datum, emitter: NmeaEmitter,
                 utc_of: Callable[[float], dt.datetime], ns_of: Callable[[float], int],
                 session: OutputSession | None = None, score_threshold: float = 0.5,
                 clock: NmeaClock | None = None):
        self.cfg, self.emitter = cfg, emitter
        self.plane = Plane.of(plane)
        self.utc_of, self.ns_of = utc_of, ns_of
        self.session = session
        self.score_threshold = score_threshold
        self.clock = clock
        self.last: FusedState | None = None
        self.last_gps: GpsFix | None = None          # the newest epoch with a fix: GGA quality, satellites
        self.track = PublishedTrack()
        self.altitude = AltitudeFilter(self.plane.datum.alt_m)

    def gps(self, reading) -> None:
        fix = reading.fix
        if self.clock is not None and fix.has_fix:
            # only an epoch with a fix: a receiver's cold start sends its firmware's default date
            # (1980-01-06, 2006) beside status V, and that time must not set the clock
            self.clock.observe(fix.utc, reading.t_valid)
        if fix.has_fix:
            self.last_gps = fix
            self.altitude.gps(reading.t_valid, fix.alt_msl_m, fix.geoid_sep_m)
        if self.session is not None:
            self.session.gps(self.ns_of(reading.t_valid), fix, reading.sigma_m)

    def vision(self, result) -> None:
        if self.session is None:
            return
        ns = self.ns_of(result.t_frame)
        self.session.vision(ns, result.estimates)
        if isinstance(result.jpeg, bytes):
            self.session.frame(ns, result.jpeg, result.detections, self.score_threshold)

    def fused(self, state: FusedState, events: list[HealthEvent], status: dict) -> None:
        if not self.altitude.from_gps:            # the loop's plane may have moved to the first fix
            self.altitude.alt_m = self.plane.datum.alt_m
        point = self.track.follow(state)
        fix = nmea_fix(state, self.plane.datum, self.utc_of(state.t), self.cfg.output, self.cfg.gps.uere_m,
                       self.last_gps, point, self.altitude)
        data = self.emitter.emit(fix)
        self.emitter.stats.publisher = self.report()
        for event in events:
            log.info("%s: %s -> %s (%s)", event.sensor, event.old, event.new, event.reason)
            if self.session is not None:
                self.session.health(self.ns_of(event.t), event)
        if point is not None and point.reset:
            log.info("published track reset onto the filter (%.1f m away)", point.gap_m)
        if self.session is not None:
            ns = self.ns_of(state.t)
            extra = {**status, "time_source": self.clock.source if self.clock is not None else "host",
                     "track_resets": self.track.resets}
            if point is not None:
                extra.update(track_gap_m=round(point.gap_m, 3), track_reset=point.reset)
            self.session.fused(ns, state, extra, point, round(self.altitude.alt_m, 2))
            self.session.nmea(ns, data)
        self.last = state

    def report(self) -> dict:
        """The outputs' own counters (in the emitter's stats, so in the run's and replay's reports)."""
        return {"track_resets": self.track.resets, "altitude_source": "gps" if self.altitude.from_gps else "datum",
                "geoid_sep_m": self.altitude.geoid_sep_m}

    def close(self) -> None:
        try:
            self.emitter.close()
        finally:
            if self.session is not None:
                self.session.close()
