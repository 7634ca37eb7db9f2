"""``edge run``: the loop on the robot.

Threads: one per source (:mod:`.sources`), one for vision, and the fusion thread, which owns
the filter. The fusion thread takes sensor data and vision results from one queue in arrival
order and publishes an output epoch every 1/``output.rate_hz`` s; it never waits for vision
(vision's results arrive when they are done and enter as late measurements of their frame's
time). The vision thread takes the newest frame whenever it is free and its rate allows, with
the filter's last published position as the place recognizer's shortlist.

systemd: READY once the models are loaded and the sources started; STATUS every few seconds;
WATCHDOG from the fusion thread each epoch, so a stuck filter is restarted; SIGTERM stops every
thread, closes the outputs and returns within about a second.
"""

from __future__ import annotations

import datetime as dt
import logging
import queue
import signal
import threading
import time

from firmware_bridge.nmea_out.emitter import NmeaEmitter

from .config import LoopConfig, check_devices
from .core import FusionCore
from .outputs import OutputSession, make_sink
from .publisher import Publisher
from .scheduler import LatestFrame
from .sdnotify import Notifier
from .sources import CameraSource, CompassSource, GpsSource
from .vision import VisionStage

log = logging.getLogger(__name__)
STATUS_EVERY_S = 5.0


class MissingDevices(OSError):
    pass


class Service:
    def __init__(self, cfg: LoopConfig, notifier: Notifier | None = None):
        problems = check_devices(cfg)
        if problems:
            raise MissingDevices("cannot start: " + "; ".join(problems))
        self.cfg = cfg
        self.notifier = notifier or Notifier()
        self.stop = threading.Event()
        self.queue: queue.Queue = queue.Queue(maxsize=10000)
        self.slot = LatestFrame()
        self.vision = VisionStage(cfg.vision)
        self.core = FusionCore(self.vision.datum, cfg)
        self.sinks = [make_sink(s) for s in cfg.output.nmea]
        self.emitter = NmeaEmitter(self.sinks, sentences=tuple(cfg.output.sentences), talker=cfg.output.talker,
                                   rate_hz=cfg.output.rate_hz)
        self.session = None
        mono0, wall0 = time.monotonic(), time.time()
        self._wall_of = lambda t: wall0 + (t - mono0)
        if cfg.output.mcap:
            self.session = OutputSession(cfg.output.mcap, {"generator": "edge run", "config": cfg.to_json(),
                                                           "datum": self.vision.datum.__dict__}, self.vision.datum)
        self.publisher = Publisher(self.core, cfg, self.emitter, self._utc_of,
                                   lambda t: int(self._wall_of(t) * 1e9), self.session)
        self.compass = CompassSource(cfg.compass, self.queue)
        self.sources = [CameraSource(cfg.camera, self.slot), GpsSource(cfg.gps, self.queue), self.compass]
        self.prior = None
        self.epochs = 0
        self.vision_frames = 0

    def _utc_of(self, t: float) -> dt.datetime:
        return self.emitter.next_utc(self._wall_of(t), resolution_s=0.01)

    # -- vision thread --------------------------------------------------------------------------
    def _vision_loop(self) -> None:
        gap = 1.0 / self.cfg.vision.max_rate_hz
        next_start = 0.0
        while not self.stop.is_set():
            now = time.monotonic()
            if now < next_start:
                self.stop.wait(next_start - now)
                continue
            item = self.slot.take()
            if item is None:
                self.stop.wait(0.01)
                continue
            frame, t_frame = item
            next_start = time.monotonic() + gap
            true = self.compass.last_true_deg           # the compass, for edge_compass (as in replay)
            magnetic = None if true is None else (true - self.cfg.compass.declination_deg) % 360.0
            try:
                result = self.vision.process(frame, t_frame, prior=self.prior, compass_deg=magnetic)
            except Exception as exc:          # a bad frame must not stop vision
                log.error("vision failed on a frame: %s", exc)
                continue
            if result is not None:
                self.vision_frames += 1
                self.queue.put(("vision", time.monotonic(), result))

    # -- fusion thread (the caller's) -----------------------------------------------------------
    def run(self, duration_s: float | None = None) -> dict:
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, lambda *_: self.stop.set())
        for s in self.sources:
            s.start(self.stop)
        vision = threading.Thread(target=self._vision_loop, name="vision", daemon=True)
        vision.start()
        start = time.monotonic()
        period = 1.0 / self.cfg.output.rate_hz
        next_out = start + period
        next_status = start
        watchdog_every = self.notifier.watchdog_s / 2 if self.notifier.watchdog_s else None
        next_watchdog = start
        self.notifier.ready(self.status_line())
        try:
            while not self.stop.is_set():
                now = time.monotonic()
                if duration_s is not None and now - start >= duration_s:
                    break
                try:
                    item = self.queue.get(timeout=max(next_out - now, 0.0))
                except queue.Empty:
                    item = None
                if item is not None:
                    self._dispatch(item)
                now = time.monotonic()
                if now >= next_out:
                    self.publisher.publish(now, {"vision_level": self.vision.scheduler.level})
                    self.prior = self.core.prior()
                    self.epochs += 1
                    next_out += period
                    if now - next_out > period:           # fell behind: skip, never burst
                        next_out = now + period
                    if watchdog_every is not None and now >= next_watchdog:
                        self.notifier.watchdog()
                        next_watchdog = now + watchdog_every
                if now >= next_status:
                    self.notifier.status(self.status_line())
                    next_status = now + STATUS_EVERY_S
        finally:
            self.notifier.stopping()
            self.stop.set()
            deadline = time.monotonic() + 1.0       # SIGTERM to exit within 2 s, whatever a thread does
            for s in self.sources:
                s.join(max(deadline - time.monotonic(), 0.0))
            vision.join(max(deadline - time.monotonic(), 0.0))
            try:
                self.emitter.close()
            finally:
                if self.session is not None:
                    self.session.close()
        return self.summary(time.monotonic() - start)

    def _dispatch(self, item) -> None:
        kind, t, data = item
        if kind == "gga":
            if self.cfg.gps.early_gga:
                self.core.on_gga(t, data)
        elif kind == "gps":
            self.core.on_gps(t, data)
            self.publisher.gps_input((data.t_mono or t) - self.cfg.gps.latency_s, data)   # its time of validity
        elif kind == "compass":
            self.core.on_compass(t, *data)
        elif kind == "vision":
            self.core.on_vision(data.t_frame, data.estimates.get(self.cfg.vision.fuse))
            if self.session is not None:
                self.session.vision(int(self._wall_of(data.t_frame) * 1e9), data.estimates)

    def status_line(self) -> str:
        s = self.publisher.last
        where = "no fix yet" if s is None or not s.initialised else f"{s.mode}, sigma {s.sigma_m:.1f} m"
        errors = [f"{x.name}: {x.error}" for x in self.sources if x.error]
        return (f"GPS {self.core.gps_health.state}, compass {self.core.compass_health.state}, {where}; "
                f"{self.vision_frames} frames localized" + (f"; {'; '.join(errors)}" if errors else ""))

    def summary(self, seconds: float) -> dict:
        return {"seconds": seconds, "epochs": self.epochs, "vision_frames": self.vision_frames,
                "frames_dropped": self.slot.dropped, "sources": {s.name: {"count": s.count, "error": s.error}
                                                                 for s in self.sources},
                "gps": self.core.gps_health.state, "compass": self.core.compass_health.state,
                "nmea": dict(self.emitter.stats.__dict__), "scheduler": self.vision.scheduler.report(),
                "health_events": [e.to_json() for e in self.core.events]}
