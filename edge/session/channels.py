"""A session's channels as plain arrays: compass counts, NMEA bytes, truth, labels."""

from __future__ import annotations

import numpy as np

from firmware_bridge.compass.recording import CountsRecording

from . import format as fmt
from .reader import SessionReader


def compass_recording(reader: SessionReader) -> tuple[CountsRecording, dict]:
    """The raw compass counts (time in seconds from the session start) and the chip's
    configuration record (chip, gain, rate, calibration, declination)."""
    config: dict = {}
    t, counts = [], []
    start = None
    for m in reader.messages([fmt.TOPIC_COMPASS, fmt.TOPIC_COMPASS_CONFIG]):
        start = m.log_time_ns if start is None else start
        if m.topic == fmt.TOPIC_COMPASS_CONFIG:
            config = m.data
        else:
            t.append((m.log_time_ns - start) / 1e9)
            counts.append((m.data["x"], m.data["y"], m.data["z"]))
    if not counts:
        raise ValueError(f"{reader.path}: no compass channel")
    return CountsRecording(np.array(t), np.array(counts, int), float(config.get("lsb_per_gauss", 1090.0))), config


def nmea_chunks(reader: SessionReader) -> list[tuple[float, bytes]]:
    """(seconds since the first NMEA byte, bytes) as they arrived."""
    out, start = [], None
    for m in reader.messages([fmt.TOPIC_NMEA]):
        start = m.log_time_ns if start is None else start
        out.append(((m.log_time_ns - start) / 1e9, m.data["bytes"]))
    return out


def truth(reader: SessionReader) -> dict[str, np.ndarray]:
    """Arrays of the truth channel: t_ns and every field of /truth/state."""
    rows = [(m.log_time_ns, m.data) for m in reader.messages([fmt.TOPIC_TRUTH_STATE])]
    if not rows:
        raise ValueError(f"{reader.path}: no truth channel")
    out = {"t_ns": np.array([r[0] for r in rows], np.int64)}
    for key in ("east_m", "north_m", "heading_true_deg", "heading_mag_deg", "speed_mps", "yaw_rate_dps"):
        out[key] = np.array([r[1][key] for r in rows], float)
    return out


def labels(reader: SessionReader) -> list[dict]:
    return [m.data for m in reader.messages([fmt.TOPIC_LABELS])]
