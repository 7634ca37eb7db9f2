"""A recorded session played back behind the same interfaces as the devices.

Each source turns its channel into what its live counterpart produces, stamped on the session's
clock (seconds from the session's start):
- GPS: the serial bytes as they arrived, through the project's NMEA reader: each GGA sentence
  as it arrives (``gga``), and each epoch (``gps``), closed by the same idle rule as
  :class:`firmware_bridge.gps_serial.SerialGpsReader` (``t_mono`` of each fix is its first
  sentence's arrival, as on the robot);
- compass: the raw counts through the chip's register-level emulator and the real driver,
  then the recorded calibration, to magnetic headings (the loop's compass adapter adds the
  declination, as on the robot);
- accelerometer (where the session has one): the raw counts through the MPU-6050's emulator and
  the real driver, turned into the robot's axes by the recorded orientation;
- camera: the JPEG frames, undecoded (the vision stage decodes the frames it takes).
``merged`` interleaves them in time order.
"""

from __future__ import annotations

import datetime as dt
import heapq
from collections.abc import Iterator

import numpy as np

from firmware_bridge.gps_serial import GpsSerialConfig
from firmware_bridge.nmea.reader import NmeaReader
from firmware_bridge.nmea.sentences import GGA

from ..adapters.compass import CompassSample
from ..compass.calibration import CompassCalibration
from ..compass.mounting import parse_orientation
from ..compass.heading import CompassHeading
from ..compass.replay import replay_accel, replay_recording
from ..session import format as fmt
from ..session.channels import accel_recording, compass_recording, fields
from ..session.reader import SessionReader
from .config import CHIP_RATES_HZ
from .events import AccelEvent, CompassEvent, FrameEvent, GgaEvent, GpsEpochEvent


def session_start_ns(reader: SessionReader) -> int:
    meta = reader.metadata
    if "start_utc" in meta:
        return int(dt.datetime.fromisoformat(meta["start_utc"]).timestamp() * 1e9)
    first = next(iter(reader.messages()), None)
    if first is None:
        raise ValueError(f"{reader.path}: an empty session")
    return first.log_time_ns


def gps_events(reader: SessionReader, t0_ns: int, baud: int | None = None,
               nmea: NmeaReader | None = None) -> Iterator[GgaEvent | GpsEpochEvent]:
    """The recorded NMEA as the serial reader yields it; ``nmea``: the reader to use (its
    ``stats`` then say what it refused, by reason)."""
    nmea = nmea if nmea is not None else NmeaReader()
    baud = baud or int(reader.metadata.get("gps", {}).get("baud", 4800))
    idle = GpsSerialConfig("replay").idle_for(baud)
    for m in reader.messages([fmt.TOPIC_NMEA]):
        t = (m.log_time_ns - t0_ns) / 1e9
        since = nmea.epoch_open_since()
        if since is not None and t - since > idle:
            nmea.close_epoch()
            for fix in nmea.take_fixes():
                yield GpsEpochEvent(since + idle, fix)
        for sentence in nmea.feed(fields(reader, m, ("bytes",), bytes)["bytes"], t):
            if isinstance(sentence, GGA):           # as the serial reader yields it: at once
                yield GgaEvent(t, sentence)
        for fix in nmea.take_fixes():
            yield GpsEpochEvent(t, fix)
    nmea.flush()
    for fix in nmea.take_fixes():
        yield GpsEpochEvent(fix.t_mono or 0.0, fix)


def compass_events(reader: SessionReader, t0_ns: int) -> Iterator[CompassEvent]:
    """The recorded counts through the emulator and the real driver, with the recorded
    calibration: magnetic headings and the calibrated field's magnitude (uT)."""
    first = next(iter(reader.messages([fmt.TOPIC_COMPASS])), None)
    if first is None:
        return
    recording, config = compass_recording(reader)
    cal = CompassCalibration.from_json(config["calibration"]) if config.get("calibration") else None
    chip = config.get("chip", "hmc5883l")
    rate = config.get("rate_hz")      # the chip's recorded rate where it is one of the chip's (an imported
    # recording's magnetometer, e.g. a GoPro's 25 Hz, is replayed at the chip's default, its samples held)
    known = isinstance(rate, (int, float)) and not isinstance(rate, bool) and float(rate) in CHIP_RATES_HZ.get(chip, ())
    rep = replay_recording(recording, chip, cal, rate_hz=float(rate) if known else None)
    if not rep.readings:
        return
    raw = np.array([r.gauss for r in rep.readings])
    field_ut = np.linalg.norm(raw if cal is None else cal.apply(raw), axis=1) * 100.0
    robot = CompassHeading(cal).field_robot(raw)          # for tilt compensation in the loop
    offset = (first.log_time_ns - t0_ns) / 1e9 - float(recording.t_s[0])
    for r, h, f, b in zip(rep.readings, rep.heading_mag_deg, field_ut, robot):
        yield CompassEvent(CompassSample(offset + r.t, float(h), float(f), (float(b[0]), float(b[1]), float(b[2]))))


def accel_events(reader: SessionReader, t0_ns: int) -> Iterator[AccelEvent]:
    """The recorded accelerometer (if any) through its emulator and driver: specific force in the
    robot's axes (m/s^2)."""
    recorded = accel_recording(reader)
    if recorded is None:
        return
    t_ns, counts, config = recorded
    try:
        mounting = parse_orientation(str(config.get("orientation", "x=forward,y=left,z=up")))
    except ValueError as exc:
        raise ValueError(f"{reader.path}: {fmt.TOPIC_ACCEL_CONFIG}: orientation: {exc}") from None
    t_s = (t_ns - t0_ns) / 1e9
    readings, _ = replay_accel(t_s, counts, float(config["lsb_per_g"]), range_g=float(config.get("range_g", 2.0)))
    for r in readings:
        f = mounting @ r.vector_mps2
        yield AccelEvent(r.t, (float(f[0]), float(f[1]), float(f[2])))


def frame_events(reader: SessionReader, t0_ns: int) -> Iterator[FrameEvent]:
    for m in reader.messages([fmt.TOPIC_IMAGE]):
        if m.data is None:               # every stored byte passed its CRC: the writer's error
            raise ValueError(f"{reader.path}: {m.topic} message at {m.log_time_ns} ns: undecodable")
        yield FrameEvent((m.log_time_ns - t0_ns) / 1e9, m.data.data)


def merged(reader: SessionReader, t0_ns: int, camera: bool = True, nmea: NmeaReader | None = None) -> Iterator:
    """Every source's events in time order (a stable merge: same-time events keep source order);
    ``nmea``: the NMEA reader of the GPS stream (for its refusal counts)."""
    streams = [gps_events(reader, t0_ns, nmea=nmea), compass_events(reader, t0_ns), accel_events(reader, t0_ns)]
    if camera:
        streams.append(frame_events(reader, t0_ns))
    return heapq.merge(*streams, key=lambda e: e.t)
