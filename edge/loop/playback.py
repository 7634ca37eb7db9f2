"""A recorded session played back behind the same interfaces as the devices.

Each source turns its channel into what its live counterpart produces, stamped on the session's
clock (seconds from the session's start):
- GPS: the serial bytes as they arrived, through the project's NMEA reader: each GGA sentence
  as it arrives (``gga``), and each epoch (``gps``), closed by the same idle rule as
  :class:`firmware_bridge.gps_serial.SerialGpsReader` (``t_mono`` of each fix is its first
  sentence's arrival, as on the robot);
- compass: the raw counts through the chip's register-level emulator and the real driver,
  then the recorded calibration and declination (as :mod:`edge.compass.replay`);
- camera: the JPEG frames, undecoded (the vision stage decodes the frames it takes).
``merged`` interleaves them in time order.
"""

from __future__ import annotations

import datetime as dt
import heapq
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from firmware_bridge.gps_serial import GpsSerialConfig
from firmware_bridge.nmea.reader import NmeaReader
from firmware_bridge.nmea.sentences import GGA

from ..compass.calibration import CompassCalibration
from ..compass.heading import CompassHeading
from ..compass.replay import replay_recording
from ..session import format as fmt
from ..session.channels import compass_recording
from ..session.reader import SessionReader


@dataclass(frozen=True)
class Event:
    t: float          # s since the session start
    kind: str         # gps, compass, frame
    data: object      # GpsFix; (true heading deg, field uT); JPEG bytes


def session_start_ns(reader: SessionReader) -> int:
    meta = reader.metadata
    if "start_utc" in meta:
        return int(dt.datetime.fromisoformat(meta["start_utc"]).timestamp() * 1e9)
    first = next(iter(reader.messages()), None)
    if first is None:
        raise ValueError(f"{reader.path}: an empty session")
    return first.log_time_ns


def gps_events(reader: SessionReader, t0_ns: int, baud: int | None = None) -> Iterator[Event]:
    nmea = NmeaReader()
    baud = baud or int(reader.metadata.get("gps", {}).get("baud", 4800))
    idle = GpsSerialConfig("replay").idle_for(baud)
    for m in reader.messages([fmt.TOPIC_NMEA]):
        t = (m.log_time_ns - t0_ns) / 1e9
        since = nmea.epoch_open_since()
        if since is not None and t - since > idle:
            nmea.close_epoch()
            for fix in nmea.take_fixes():
                yield Event(since + idle, "gps", fix)
        if m.data is None:
            continue
        for sentence in nmea.feed(m.data["bytes"], t):
            if isinstance(sentence, GGA):           # as the serial reader yields it: at once
                yield Event(t, "gga", sentence)
        for fix in nmea.take_fixes():
            yield Event(t, "gps", fix)
    nmea.flush()
    for fix in nmea.take_fixes():
        yield Event(fix.t_mono or 0.0, "gps", fix)


def compass_events(reader: SessionReader, t0_ns: int, declination_deg: float | None = None) -> Iterator[Event]:
    first = next(iter(reader.messages([fmt.TOPIC_COMPASS])), None)
    if first is None:
        return
    recording, config = compass_recording(reader)
    cal = CompassCalibration.from_json(config["calibration"]) if config.get("calibration") else None
    decl = config.get("declination_deg", 0.0) if declination_deg is None else declination_deg
    chip = config.get("chip", "hmc5883l")
    rep = replay_recording(recording, chip, cal, declination_deg=decl)
    if not rep.readings:
        return
    pipeline = CompassHeading(cal, decl)
    raw = np.array([r.gauss for r in rep.readings])
    field_ut = np.linalg.norm(pipeline.calibration.apply(raw), axis=1) * 100.0
    offset = (first.log_time_ns - t0_ns) / 1e9 - float(recording.t_s[0])
    for r, h, f in zip(rep.readings, rep.heading_true_deg, field_ut):
        yield Event(offset + r.t, "compass", (float(h), float(f)))


def frame_events(reader: SessionReader, t0_ns: int) -> Iterator[Event]:
    for m in reader.messages([fmt.TOPIC_IMAGE]):
        if m.data is not None:
            yield Event((m.log_time_ns - t0_ns) / 1e9, "frame", m.data.data)


def merged(reader: SessionReader, t0_ns: int, camera: bool = True,
           declination_deg: float | None = None) -> Iterator[Event]:
    """Every source's events in time order (a stable merge: same-time events keep source order).
    ``declination_deg``: the loop's (default: the one the session recorded)."""
    streams = [gps_events(reader, t0_ns), compass_events(reader, t0_ns, declination_deg)]
    if camera:
        streams.append(frame_events(reader, t0_ns))
    return heapq.merge(*streams, key=lambda e: e.t)
