"""Each output epoch: the fused fix at that time, as NMEA to every sink and into the output
session, with the health transitions since the last epoch."""

from __future__ import annotations

import datetime as dt
import logging
from collections.abc import Callable

from firmware_bridge.nmea_out.emitter import NmeaEmitter

from ..fusion.measurements import gps_sigma_m
from .config import LoopConfig
from .core import FusedState, FusionCore
from .outputs import OutputSession, nmea_fix

log = logging.getLogger("edge.health")


class Publisher:
    def __init__(self, core: FusionCore, cfg: LoopConfig, emitter: NmeaEmitter,
                 utc_of: Callable[[float], dt.datetime], ns_of: Callable[[float], int],
                 session: OutputSession | None = None):
        self.core, self.cfg, self.emitter = core, cfg, emitter
        self.utc_of, self.ns_of = utc_of, ns_of
        self.session = session
        self._events_seen = 0
        self.last: FusedState | None = None

    def publish(self, t: float, extra: dict | None = None) -> FusedState:
        state = self.core.fused(t)
        fix = nmea_fix(state, self.core.datum, self.utc_of(t), self.cfg.output, self.cfg.gps.uere_m,
                       self.core.last_gps)
        data = self.emitter.emit(fix)
        for event in self.core.events[self._events_seen:]:
            log.info("%s: %s -> %s (%s)", event.sensor, event.old, event.new, event.reason)
            if self.session is not None:
                self.session.health(self.ns_of(event.t), event)
        if self.session is not None:
            ns = self.ns_of(t)
            self.session.fused(ns, state, extra)
            self.session.nmea(ns, data)
        self._events_seen = len(self.core.events)
        self.last = state
        return state

    def gps_input(self, t: float, fix) -> None:
        if self.session is not None:
            sigma = gps_sigma_m(fix.sigma_lat_m, fix.sigma_lon_m, fix.hdop, self.cfg.gps.uere_m)
            self.session.gps(self.ns_of(t), fix, sigma)
