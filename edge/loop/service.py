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

import logging
import queue
import signal
import threading
import time

from firmware_bridge.nmea_out.budget import ardupilot_warning

from .config import LoopConfig, check_devices
from .events import FrameEvent, OdometryEvent, VisionEvent
from .outputs import make_sink
from .runtime import build_runtime
from .scheduler import LatestFrame
from .sdnotify import Notifier
from .sources import AccelSource, CameraSource, CompassSource, GpsSource

log = logging.getLogger(__name__)
STATUS_EVERY_S = 5.0
NIS_HISTORY = 1000        # NIS samples kept per sensor (the newest; the service reports none of them): a
                          # service that runs for days must not keep every one (the replay report does)
EVENT_HISTORY = 1000      # health events kept for the final report (the newest; every one is published
                          # to the sinks as it happens, and the report counts them all)


class MissingDevices(OSError):
    pass


def _build_sinks(specs: list[str]) -> list:
    """Every configured NMEA sink; where one cannot be built, those already built are closed
    (a pty link, a TCP socket, a serial thread left behind would outlive the failed start)."""
    sinks = []
    try:
        for spec in specs:
            sinks.append(make_sink(spec))
    except BaseException:
        for sink in sinks:
            sink.close()
        raise
    return sinks


class Service:
    """The live driver: source threads and the vision thread put typed events on one queue;
    the fusion thread (the caller's) hands them to ``Loop.handle`` and publishes every
    1/``output.rate_hz`` s."""

    def __init__(self, cfg: LoopConfig, notifier: Notifier | None = None):
        problems = check_devices(cfg)
        if problems:
            raise MissingDevices("cannot start: " + "; ".join(problems))
        self.cfg = cfg
        self.notifier = notifier or Notifier()
        self.stop = threading.Event()
        self.queue: queue.Queue = queue.Queue(maxsize=10000)
        self.slot = LatestFrame()
        mono0, wall_ns0 = time.monotonic(), time.time_ns()
        self.rt = build_runtime(cfg, ns_of=lambda t: wall_ns0 + int((t - mono0) * 1e9),
                                nmea_sinks=_build_sinks(cfg.output.nmea), mcap=cfg.output.mcap or None,
                                metadata={"generator": "edge run"}, latency="measured", wall_clock_utc=True,
                                nis_history=NIS_HISTORY, event_history=EVENT_HISTORY)
        self.loop = self.rt.loop
        self.vision = self.rt.vision
        for sink in self.rt.emitter.sinks:        # the line budget itself is a configuration check
            baud = getattr(sink, "baud", None)
            warning = baud and ardupilot_warning(cfg.output.sentences, baud)
            if warning:
                log.warning("%s: %s", sink.describe(), warning)
        self.compass = CompassSource(cfg.compass, self.queue)
        self.odometry_slot = LatestFrame() if self.rt.odometry is not None else None    # every frame it can take
        self.sources = [CameraSource(cfg.camera, self.slot, *([self.odometry_slot] if self.odometry_slot else [])),
                        GpsSource(cfg.gps, self.queue), self.compass]
        self.accel = AccelSource(cfg.imu, self.queue) if cfg.imu.fitted else None
        if self.accel is not None:
            self.sources.append(self.accel)
        self.prior = None
        self.vision_awake = True          # the fusion thread's verdict: off the map, vision sleeps
        self.epochs = 0
        self.vision_frames = 0
        self.frames_off_map = 0
        self.odometry_error = ""
        self._frame_reported: float | None = None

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
            if not self.vision_awake:
                self.frames_off_map += 1
                continue
            try:
                result = self.vision.process(frame, t_frame, prior=self.prior, compass_deg=self.loop.last_compass_magnetic)
            except Exception as exc:          # a bad frame must not stop vision
                log.error("vision failed on a frame: %s", exc)
                continue
            if result is not None:
                self.vision_frames += 1
                self.queue.put(VisionEvent(time.monotonic(), result))

    # -- visual odometry thread -----------------------------------------------------------------
    def _odometry_loop(self) -> None:
        """Each frame the camera gives (a frame it could not take in time widens the next pair;
        past ``odometry.max_gap_s`` the pair is not made), its step onto the queue."""
        while not self.stop.is_set():
            item = self.odometry_slot.take()
            if item is None:
                self.stop.wait(0.005)
                continue
            frame, t_frame = item
            try:
                step = self.rt.odometry.step(frame, t_frame)
            except ValueError as exc:          # frames the intrinsics do not describe: off, said once
                log.error("visual odometry off: %s", exc)
                self.odometry_error = str(exc)
                return
            if step is not None:
                self.queue.put(OdometryEvent(time.monotonic(), step))

    # -- fusion thread (the caller's) -----------------------------------------------------------
    def run(self, duration_s: float | None = None) -> dict:
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, lambda *_: self.stop.set())
        for s in self.sources:
            s.start(self.stop)
        vision = threading.Thread(target=self._vision_loop, name="vision", daemon=True)
        vision.start()
        odometry = None
        if self.odometry_slot is not None:
            odometry = threading.Thread(target=self._odometry_loop, name="odometry", daemon=True)
            odometry.start()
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
                    event = self.queue.get(timeout=max(next_out - now, 0.0))
                except queue.Empty:
                    event = None
                if event is not None:
                    self.loop.handle(event)
                now = time.monotonic()
                if now >= next_out:
                    frame_t = self.slot.last_t           # the camera's newest frame: it is alive
                    if frame_t is not None and frame_t != self._frame_reported:
                        self._frame_reported = frame_t
                        self.loop.handle(FrameEvent(frame_t, None))
                    self.loop.publish(now, {"vision_level": self.vision.scheduler.level})
                    self.prior = self.loop.prior(now)
                    self.vision_awake = self.loop.vision_wanted(now)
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
            if odometry is not None:
                odometry.join(max(deadline - time.monotonic(), 0.0))
            self.rt.close()
        return self.summary(time.monotonic() - start)

    def status_line(self) -> str:
        s = self.rt.publisher.last
        where = "no fix yet" if s is None or not s.initialised else f"{s.mode}, sigma {s.sigma_m:.1f} m"
        notes = [f"{x.name}: {x.error}" for x in self.sources if x.error]
        if self.rt.clock.source == "host":
            notes.append("NMEA time from the host clock (no receiver time yet)")
        if self.rt.publisher.track.resets:
            notes.append(f"{self.rt.publisher.track.resets} track resets")
        if self.odometry_error:
            notes.append(f"visual odometry off: {self.odometry_error}")
        return (f"GPS {self.loop.gps_health.state}, compass {self.loop.compass_health.state}, "
                f"camera {self.loop.camera.state}, {where}; "
                f"{self.vision_frames} frames localized" + (f", {self.frames_off_map} asleep off the map"
                                                      if self.frames_off_map else "")
                + (f"; {'; '.join(notes)}" if notes else ""))

    def odometry_report(self) -> dict:
        """Visual odometry: on or why not, its steps and why frames gave none, the frames it
        could not take in time."""
        odo = self.rt.odometry
        if odo is None and not self.odometry_error:
            why = "odometry.enabled = false" if not self.cfg.odometry.enabled else "camera.height_m not set"
            return {"on": False, "why": why}
        return {"on": not self.odometry_error, "error": self.odometry_error or None,
                "counts": dict(sorted(odo.counts.items())) if odo is not None else {},
                "frames_dropped": self.odometry_slot.dropped if self.odometry_slot else 0,
                "steps_to_the_loop": self.loop.counts.get("odometry_steps", 0)}

    def summary(self, seconds: float) -> dict:
        return {"seconds": seconds, "epochs": self.epochs, "vision_frames": self.vision_frames,
                "frames_dropped": self.slot.dropped, "frames_off_map": self.frames_off_map,
                "refusals": {k: v for k, v in sorted(self.loop.counts.items()) if "refused" in k or "overruled" in k},
                "sources": {s.name: {"count": s.count, "error": s.error,
                                     **({"dropped": s.dropped} if hasattr(s, "dropped") else {})}
                            for s in self.sources},
                "gps_fixes_refused": dict(sorted(self.loop.gps.refused.items())),   # claimed, but unusable
                "gps": self.loop.gps_health.state, "compass": self.loop.compass_health.state,
                "camera": self.loop.camera.state, "compass_chip": self.compass.health,
                **({"accelerometer": self.accel.health,
                    "tilt_compensated": self.loop.counts.get("compass_tilt_compensated", 0)} if self.accel else {}),
                "nmea": dict(self.rt.emitter.stats.__dict__), "scheduler": self.vision.scheduler.report(),
                "odometry": self.odometry_report(),
                "health_events": [e.to_json() for e in self.loop.events],
                "health_events_total": self.loop.events_total}
