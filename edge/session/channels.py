"""A session's channels as plain arrays: compass counts, NMEA bytes, truth, labels.

Every message here passed its chunk's CRC, so one that does not hold what its channel's
schema says (undecodable, a field missing or not a number) is its writer's error: it is
refused with a ValueError naming the file, the topic and the time, never skipped in silence.
A channel that is absent raises ``MissingChannel``.
"""

from __future__ import annotations

import numpy as np

from firmware_bridge.compass.recording import CountsRecording

from . import format as fmt
from .reader import SessionMessage, SessionReader


class MissingChannel(ValueError):
    """The session has no message on a channel the caller needs."""


def fields(reader: SessionReader, m: SessionMessage, keys: tuple[str, ...] = (), kind=(int, float)) -> dict:
    """``m``'s JSON object, each of ``keys`` present and of ``kind`` (numbers by default);
    ValueError where its writer stored something else."""
    where = f"{reader.path}: {m.topic} message at {m.log_time_ns} ns"
    if not isinstance(m.data, dict):
        raise ValueError(f"{where}: not a JSON object ({'undecodable' if m.data is None else type(m.data).__name__})")
    for key in keys:
        value = m.data.get(key)
        if isinstance(value, bool) or not isinstance(value, kind):
            raise ValueError(f"{where}: {key!r} is {value!r}")
    return m.data


def compass_recording(reader: SessionReader) -> tuple[CountsRecording, dict]:
    """The raw compass counts (time in seconds from the session start) and the chip's
    configuration record (chip, gain, rate, calibration, declination)."""
    config: dict = {}
    t, counts = [], []
    start = None
    for m in reader.messages([fmt.TOPIC_COMPASS, fmt.TOPIC_COMPASS_CONFIG]):
        start = m.log_time_ns if start is None else start
        if m.topic == fmt.TOPIC_COMPASS_CONFIG:
            config = fields(reader, m)
        else:
            d = fields(reader, m, ("x", "y", "z"), int)
            t.append((m.log_time_ns - start) / 1e9)
            counts.append((d["x"], d["y"], d["z"]))
    if not counts:
        raise MissingChannel(f"{reader.path}: no compass channel")
    return CountsRecording(np.array(t), np.array(counts, int), float(config.get("lsb_per_gauss", 1090.0))), config


def accel_recording(reader: SessionReader) -> tuple[np.ndarray, np.ndarray, dict] | None:
    """The accelerometer's raw counts: log times (ns), counts (n, 3) and its configuration record;
    None where the session has no accelerometer."""
    config: dict = {}
    t, counts = [], []
    for m in reader.messages([fmt.TOPIC_ACCEL, fmt.TOPIC_ACCEL_CONFIG]):
        if m.topic == fmt.TOPIC_ACCEL_CONFIG:
            config = fields(reader, m)
        else:
            d = fields(reader, m, ("x", "y", "z"), int)
            t.append(m.log_time_ns)
            counts.append((d["x"], d["y"], d["z"]))
    if not counts:
        return None
    lsb = config.get("lsb_per_g")
    if isinstance(lsb, bool) or not isinstance(lsb, (int, float)) or not lsb > 0:
        raise ValueError(f"{reader.path}: {fmt.TOPIC_ACCEL_CONFIG}: 'lsb_per_g' is {lsb!r}")
    return np.array(t, np.int64), np.array(counts, int), config


def nmea_chunks(reader: SessionReader) -> list[tuple[float, bytes]]:
    """(seconds since the first NMEA byte, bytes) as they arrived."""
    out, start = [], None
    for m in reader.messages([fmt.TOPIC_NMEA]):
        start = m.log_time_ns if start is None else start
        out.append(((m.log_time_ns - start) / 1e9, fields(reader, m, ("bytes",), bytes)["bytes"]))
    return out


def truth(reader: SessionReader) -> dict[str, np.ndarray]:
    """Arrays of the truth channel: t_ns and every field of /truth/state."""
    keys = ("east_m", "north_m", "heading_true_deg", "heading_mag_deg", "speed_mps", "yaw_rate_dps")
    rows = [(m.log_time_ns, fields(reader, m, keys)) for m in reader.messages([fmt.TOPIC_TRUTH_STATE])]
    if not rows:
        raise MissingChannel(f"{reader.path}: no truth channel")
    out = {"t_ns": np.array([r[0] for r in rows], np.int64)}
    for key in keys:
        out[key] = np.array([r[1][key] for r in rows], float)
    return out


def labels(reader: SessionReader) -> list[dict]:
    return [fields(reader, m, ("start_s", "end_s")) for m in reader.messages([fmt.TOPIC_LABELS])]
