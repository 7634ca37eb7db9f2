"""The live sources, each on its own thread, each stamping its data with the loop's clock
(``time.monotonic``, seconds):

- :class:`CameraSource`: OpenCV on a V4L2 device (``/dev/videoN``), a GStreamer pipeline
  (``gst:...``) or a video file (played at ``rate_hz``, optionally looped); every frame goes
  into a :class:`~edge.loop.scheduler.LatestFrame` slot (never a queue);
- :class:`GpsSource`: the serial GPS reader of ``firmware_bridge`` (baud detection,
  reconnects, range-checked fields, stale data dropped: ``dropped`` counts what it refused);
  each GGA as it arrives and each completed epoch go to the loop's queue;
- :class:`CompassSource`: the HMC5883L/QMC5883L driver on an smbus2 bus (or on the
  register-level emulator, ``bus = "emulated"``), calibrated to magnetic headings (the loop's
  compass adapter adds the declination);
- :class:`AccelSource`: the MPU-6050 driver (``imu.chip``), where one is fitted beside the
  compass: specific force in the robot's axes, for the loop's tilt compensation.
A source that fails keeps retrying and says so in ``error``; the loop goes on without it.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from pathlib import Path

import numpy as np

from firmware_bridge.compass import make_driver
from firmware_bridge.gps_serial import GpsSerialConfig, SerialGpsReader
from firmware_bridge.nmea.fix import GpsFix
from firmware_bridge.nmea.sentences import GGA

from ..adapters.compass import CompassSample
from ..compass.calibration import CompassCalibration
from ..compass.heading import CompassHeading, magnetic_heading_deg
from ..compass.mounting import parse_orientation
from .config import CameraConfig, CompassConfig, GpsConfig, ImuConfig
from .events import AccelEvent, CompassEvent, GgaEvent, GpsEpochEvent
from .scheduler import LatestFrame

log = logging.getLogger(__name__)


class _Thread:
    name = "source"

    def __init__(self):
        self.error: str | None = None
        self.count = 0
        self._thread: threading.Thread | None = None

    def start(self, stop: threading.Event) -> None:
        self._thread = threading.Thread(target=self._guarded, args=(stop,), name=self.name, daemon=True)
        self._thread.start()

    def _read_chip(self, bus, make, stop: threading.Event, deliver) -> None:
        """An I2C chip's read loop: ``make(bus)`` its driver, started; each good reading to
        ``deliver`` (counted) until ``stop``; the driver's health kept in ``health``; the bus closed."""
        try:
            driver = make(bus)
            driver.start()
            while not stop.is_set():
                reading = driver.read()
                self.health = driver.health.to_json()
                if reading is None or reading.overflow:
                    stop.wait(0.01)
                    continue
                deliver(reading)
                self.count += 1
        finally:
            bus.close()

    def _guarded(self, stop: threading.Event) -> None:
        while not stop.is_set():
            try:
                self.run(stop)
                return
            except Exception as exc:      # a source must not take the loop down: say so, retry
                self.error = f"{type(exc).__name__}: {exc}"
                log.error("%s failed: %s; retrying in 1 s", self.name, self.error)
                stop.wait(1.0)

    def run(self, stop: threading.Event) -> None:
        raise NotImplementedError

    def join(self, timeout: float) -> None:
        if self._thread is not None:
            self._thread.join(timeout)


def open_capture(source: str, rate_hz: float):
    import cv2

    if source.startswith("gst:"):
        cap = cv2.VideoCapture(source[4:], cv2.CAP_GSTREAMER)
    elif source.startswith("/dev/video"):
        cap = cv2.VideoCapture(source, cv2.CAP_V4L2)
        cap.set(cv2.CAP_PROP_FPS, rate_hz)
        cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)           # the newest frame, not a driver queue
    else:
        cap = cv2.VideoCapture(source)
    if not cap.isOpened():
        raise OSError(f"camera {source}: cannot open")
    return cap


class CameraSource(_Thread):
    name = "camera"

    def __init__(self, cfg: CameraConfig, slot: LatestFrame, *more: LatestFrame):
        """Each frame goes into ``slot`` (vision's) and each of ``more`` (visual odometry's)."""
        super().__init__()
        self.cfg, self.slot, self.slots = cfg, slot, (slot, *more)
        self.is_file = not cfg.source.startswith(("gst:", "/dev/"))

    def run(self, stop: threading.Event) -> None:
        cap = open_capture(self.cfg.source, self.cfg.rate_hz)
        period = 1.0 / self.cfg.rate_hz
        due = time.monotonic()
        try:
            while not stop.is_set():
                ok, frame = cap.read()
                if not ok:
                    if self.is_file and self.cfg.loop_file:
                        cap.release()
                        cap = open_capture(self.cfg.source, self.cfg.rate_hz)
                        continue
                    if self.is_file:
                        log.warning("camera %s: end of file", self.cfg.source)
                        return
                    raise OSError(f"camera {self.cfg.source}: read failed")
                if self.is_file:                             # a file plays at the camera's rate
                    due += period
                    if stop.wait(max(due - time.monotonic(), 0.0)):
                        break
                now = time.monotonic()
                for slot in self.slots:
                    slot.put(frame, now)
                self.count += 1
        finally:
            cap.release()


class GpsSource(_Thread):
    name = "gps"

    def __init__(self, cfg: GpsConfig, out: queue.Queue):
        super().__init__()
        self.cfg, self.out = cfg, out
        self.reader = SerialGpsReader(GpsSerialConfig(cfg.port, baud=cfg.baud or None,
                                                      max_age_s=cfg.max_age_s or None))

    @property
    def dropped(self) -> dict:
        """What the reader refused or dropped: sentences rejected by reason (malformed ones
        named by field), and fixes and GGA sentences dropped as stale (older than
        ``GpsSerialConfig.max_age_s`` when delivered)."""
        nmea, serial_stats = self.reader.reader.stats, self.reader.stats
        return {"rejected": dict(nmea.rejected), "malformed_by_reason": dict(nmea.malformed_by_reason),
                "stale_epochs": serial_stats.stale_epochs, "stale_sentences": serial_stats.stale_sentences}

    def run(self, stop: threading.Event) -> None:
        for event in self.reader.events(stop):
            if isinstance(event, GGA):
                self.out.put(GgaEvent(time.monotonic(), event))
            elif isinstance(event, GpsFix):
                self.out.put(GpsEpochEvent(time.monotonic(), event))
                self.count += 1


def emulated_bus(cfg: CompassConfig, clock=time.monotonic):
    """The register-level emulator of the configured chip behind the smbus2 interface, seeing the
    earth's field at a fixed magnetic heading (no I2C bus here: tests and bench runs)."""
    from firmware_bridge.compass.emulator import EMULATORS, EarthFieldModel, EmulatedBus

    from firmware_bridge.compass.emulator.faults import parse_fault

    field = EarthFieldModel(lambda t: cfg.emulated_heading_deg, noise_ga=0.001, seed=1)
    now = clock()
    faults = (parse_fault(cfg.emulated_fault, now),) if cfg.emulated_fault else ()
    return EmulatedBus([EMULATORS[cfg.chip](field, now, faults=faults)], clock)


class CompassSource(_Thread):
    name = "compass"

    def __init__(self, cfg: CompassConfig, out: queue.Queue):
        super().__init__()
        self.cfg, self.out = cfg, out
        cal = None
        if cfg.calibration:
            import json

            cal = CompassCalibration.from_json(json.loads(Path(cfg.calibration).read_text()))
        self.heading = CompassHeading(cal)
        self.health: dict = {}
        self.last_magnetic_deg: float | None = None

    def _bus(self):
        if self.cfg.bus == "emulated":
            return emulated_bus(self.cfg)
        from smbus2 import SMBus

        return SMBus(int(self.cfg.bus))

    def run(self, stop: threading.Event) -> None:
        options = {"rate_hz": self.cfg.rate_hz}
        if self.cfg.address:
            options["address"] = self.cfg.address
        self._read_chip(self._bus(), lambda bus: make_driver(self.cfg.chip, bus, **options), stop, self._deliver)

    def _deliver(self, reading) -> None:
        field = self.heading.field_robot(np.asarray(reading.gauss))     # calibrated once
        magnetic = float(magnetic_heading_deg(field))
        field_ut = float(np.linalg.norm(field)) * 100.0
        self.out.put(CompassEvent(CompassSample(time.monotonic(), magnetic, field_ut,
                                                (float(field[0]), float(field[1]), float(field[2])))))
        self.last_magnetic_deg = magnetic


class AccelSource(_Thread):
    name = "accelerometer"

    def __init__(self, cfg: ImuConfig, out: queue.Queue):
        super().__init__()
        self.cfg, self.out = cfg, out
        self.mounting = parse_orientation(cfg.orientation)
        self.health: dict = {}

    def _bus(self):
        if self.cfg.bus == "emulated":                    # a level chip at rest (tests, bench runs)
            from firmware_bridge.compass.emulator import EmulatedBus
            from firmware_bridge.imu.emulator import Mpu6050Emulator, StillAccel

            up = self.mounting.T @ np.array([0.0, 0.0, 1.0])     # the robot's up in the chip's axes
            return EmulatedBus([Mpu6050Emulator(StillAccel(up), time.monotonic())], time.monotonic)
        from smbus2 import SMBus

        return SMBus(int(self.cfg.bus))

    def run(self, stop: threading.Event) -> None:
        from firmware_bridge.imu import make_accel_driver

        options = {"rate_hz": self.cfg.rate_hz, "range_g": self.cfg.range_g}
        if self.cfg.address:
            options["address"] = self.cfg.address
        self._read_chip(self._bus(), lambda bus: make_accel_driver(self.cfg.chip, bus, **options), stop, self._deliver)

    def _deliver(self, reading) -> None:
        f = self.mounting @ reading.vector_mps2
        self.out.put(AccelEvent(time.monotonic(), (float(f[0]), float(f[1]), float(f[2]))))
