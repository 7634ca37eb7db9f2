"""``edge record``: write a session from real devices (or their stand-ins).

Each source runs on its own thread and stamps its data with the host's UTC clock:

* camera: OpenCV ``VideoCapture`` of a V4L2 device (``0``, ``/dev/video0``), a
  GStreamer pipeline or a video file (played at its own frame rate, as a live camera
  would deliver it); frames centre-cropped to 4:3 and scaled to 320 x 240 JPEG;
* GPS: the serial GPS reader (baud detection, reconnects); every chunk of bytes is
  recorded raw, as it arrived;
* compass: the I2C driver on ``/dev/i2c-N`` (``--compass N`` or ``N:0x1e``), the chip
  found by probing; or ``emulated:CHIP[:FILE.csv]``, the register emulator driven by
  recorded counts (or a still field) on the real clock, for tests and demonstrations.

The writer is the crash-safe ``SessionWriter``: a killed recording keeps all but its
last chunk.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2

from firmware_bridge.compass import make_driver, probe_compass
from firmware_bridge.compass.bus import open_bus
from firmware_bridge.gps_serial import GpsSerialConfig, SerialGpsReader

from .frames import to_320x240
from .session.writer import SessionWriter


@dataclass
class RecordStats:
    frames: int = 0
    nmea_bytes: int = 0
    compass_samples: int = 0
    compass_health: str = "-"
    gps_state: str = "-"
    errors: list[str] = field(default_factory=list)


def open_compass(spec: str):
    """A started compass driver for ``N``, ``N:0xADDR`` or ``emulated:CHIP[:FILE.csv]``."""
    if spec.startswith("emulated"):
        from firmware_bridge.compass.emulator import EMULATORS, EarthFieldModel, EmulatedBus, RecordedField
        from firmware_bridge.compass.recording import load_counts_csv

        parts = spec.split(":", 2)
        chip = parts[1] if len(parts) > 1 and parts[1] else "hmc5883l"
        if chip not in EMULATORS:
            raise ValueError(f"unknown chip {chip!r} in --compass {spec}")
        if len(parts) > 2:
            recording = load_counts_csv(parts[2])
            start = time.monotonic()
            recorded = RecordedField(recording)

            class LiveRecording:  # the recording's time axis on the real clock, looped
                t_start, t_end = start, float("inf")

                @staticmethod
                def field_at(t):
                    span = recorded.t_end - recorded.t_start
                    return recorded.field_at(recorded.t_start + (t - start) % span)

            source = LiveRecording()
        else:
            source = EarthFieldModel(lambda t: 0.0, t_start=time.monotonic())
        emulator = EMULATORS[chip](source, time.monotonic())
        driver = make_driver(chip, EmulatedBus([emulator], time.monotonic))
    else:
        bus_text, _, addr_text = spec.partition(":")
        bus = open_bus(int(bus_text))
        if addr_text:
            address = int(addr_text, 0)
            chip = "hmc5883l" if address == 0x1E else "qmc5883l" if address == 0x0D else None
            if chip is None:
                raise ValueError(f"no known compass at address {addr_text}")
            driver = make_driver(chip, bus, address=address)
        else:
            driver = probe_compass(bus)
            if driver is None:
                raise ValueError(f"no HMC5883L or QMC5883L answers on /dev/i2c-{bus_text}")
    if not driver.start():
        raise ValueError(f"compass {spec}: {driver.health.last_error}")
    return driver


def record(out: str | Path, camera: str | None = None, gps_port: str | None = None, baud: int | None = None,
           compass: str | None = None, duration_s: float | None = None, stop: threading.Event | None = None,
           progress=print, keep_size: bool = False, intrinsics=None, arm=None,
           camera_height_m: float | None = None) -> RecordStats:
    """``intrinsics``: the camera's :class:`~edge.intrinsics.CameraIntrinsics` (``edge calibrate
    camera``), stored as the session's camera calibration for the frames as written (320x240
    unless ``keep_size``), so that mapping and localization use them; ``arm``: the camera's
    :class:`~edge.lever_arm.LeverArm` from the GPS antenna, stored as ``camera_mount``;
    ``camera_height_m``: the camera's centre above the ground (m), stored as ``camera_height_m``."""
    if not (camera or gps_port or compass):
        raise ValueError("give at least one source: --camera, --gps or --compass")
    stop = stop or threading.Event()
    stats = RecordStats()
    lock = threading.Lock()
    capture = None
    if camera is not None:
        capture = cv2.VideoCapture(int(camera) if camera.isdigit() else camera)
        if not capture.isOpened():
            raise ValueError(f"cannot open camera {camera}")
    driver = open_compass(compass) if compass else None
    metadata = {"generator": "edge record", "start_utc": time.strftime("%Y-%m-%dT%H:%M:%S+00:00", time.gmtime()),
                "sources": {"camera": camera, "gps": gps_port, "baud": baud, "compass": compass}}
    if arm is not None:
        metadata["camera_mount"] = arm.to_json()
    if camera_height_m is not None:
        metadata["camera_height_m"] = float(camera_height_m)
    stored = None
    if intrinsics is not None:
        stored = intrinsics if keep_size else intrinsics.for_pipeline()
        metadata["camera"] = stored.to_json()
    writer = SessionWriter(out, metadata)
    if stored is not None:
        writer.camera_calibration(time.time_ns(), stored.to_json())
    if driver is not None:
        writer.write("/compass/config", time.time_ns(), {
            "chip": driver.chip, "address": driver.address, "lsb_per_gauss": driver.lsb_per_gauss,
            "rate_hz": driver.rate_hz})

    def camera_loop():
        fps = capture.get(cv2.CAP_PROP_FPS) or 30.0
        is_file = camera is not None and Path(camera).is_file()  # /dev/video0 is a device, not a file
        next_t = time.monotonic()
        while not stop.is_set():
            ok, frame = capture.read()
            if not ok:
                if is_file:
                    break  # the video ended
                stats.errors.append("camera read failed")
                time.sleep(0.1)
                continue
            if intrinsics is not None and stats.frames == 0 and \
                    (frame.shape[1], frame.shape[0]) != (intrinsics.width, intrinsics.height):
                stats.errors.append(f"camera frames {frame.shape[1]}x{frame.shape[0]} are not the "
                                    f"{intrinsics.width}x{intrinsics.height} the intrinsics were calibrated at")
            img = frame if keep_size else to_320x240(frame)
            ok, jpeg = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90])
            with lock:
                if writer.closed:
                    return
                writer.image(time.time_ns(), jpeg.tobytes())
            stats.frames += 1
            if is_file:  # deliver a file at its own rate, like a live camera
                next_t += 1.0 / fps
                delay = next_t - time.monotonic()
                if delay > 0:
                    stop.wait(delay)

    def gps_loop():
        def tap(data, _t_mono):
            with lock:
                if writer.closed:
                    return
                writer.nmea(time.time_ns(), data)
            stats.nmea_bytes += len(data)

        reader = SerialGpsReader(GpsSerialConfig(gps_port, baud), on_data=tap)
        for _ in reader.events(stop):
            stats.gps_state = reader.stats.state

    def compass_loop():
        while not stop.is_set():
            reading = driver.read()
            stats.compass_health = driver.health.state
            if reading is not None:
                with lock:
                    if writer.closed:
                        return
                    writer.compass(time.time_ns(), reading.counts, reading.overflow)
                stats.compass_samples += 1

    threads = []
    for enabled, target in ((capture is not None, camera_loop), (gps_port, gps_loop), (driver, compass_loop)):
        if enabled:
            threads.append(threading.Thread(target=target, daemon=True, name=target.__name__))
    for t in threads:
        t.start()
    started = time.monotonic()
    next_report = started + 5
    try:
        while not stop.is_set():
            if duration_s is not None and time.monotonic() - started >= duration_s:
                break
            if capture is not None and not any(t.name == "camera_loop" and t.is_alive() for t in threads) \
                    and not gps_port and not driver:
                break
            if progress and time.monotonic() >= next_report:
                next_report += 5
                progress(f"  {time.monotonic() - started:.0f} s: {stats.frames} frames, {stats.nmea_bytes} NMEA bytes, "
                         f"{stats.compass_samples} compass samples (compass {stats.compass_health}, GPS {stats.gps_state})")
            stop.wait(0.1)
    finally:
        stop.set()
        for t in threads:
            t.join(timeout=15)  # a V4L2 read may take seconds to time out
        with lock:  # threads still running see the writer closed and stop writing
            writer.close()
        camera_alive = any(t.name == "camera_loop" and t.is_alive() for t in threads)
        if capture is not None and not camera_alive:
            capture.release()
        elif camera_alive:
            stats.errors.append("camera thread still blocked at exit; capture left open")
    return stats
