"""GoPro's GPMF telemetry: KLV records inside the MP4's 'gpmd' samples.

Each record: a four-character key, a type character, a structure size and a repeat
count (big-endian), then ``size * repeat`` bytes padded to 4. Type 0 nests records
(DEVC > STRM > ...). In a stream, ``SCAL`` divides the values of the data key that
follows, ``GPSU`` stamps GPS data in UTC, ``GPS5`` holds latitude, longitude, altitude
(m), 2-D and 3-D speed (m/s), ``GPSF`` the fix type, ``GPSP`` the DOP x 100, ``MAGN``
the magnetometer (uT).
"""

from __future__ import annotations

import datetime as dt
import struct
from dataclasses import dataclass

import numpy as np

_TYPES = {b"b": "b", b"B": "B", b"s": "h", b"S": "H", b"l": "i", b"L": "I", b"f": "f", b"d": "d", b"j": "q",
          b"J": "Q", b"q": "i", b"Q": "q"}
_FIXED_POINT = {b"q": 2.0**16, b"Q": 2.0**32}  # Q15.16 and Q31.32


@dataclass
class Item:
    key: str
    type: bytes
    size: int
    repeat: int
    payload: bytes
    children: list["Item"]

    def values(self) -> np.ndarray | str:
        if self.type == b"c":
            return self.payload[: self.size * self.repeat].decode("latin-1").rstrip("\x00")
        if self.type == b"U":
            return self.payload[:16].decode("ascii", "replace")
        code = _TYPES.get(self.type)
        if code is None:
            return np.frombuffer(self.payload, np.uint8)
        n = self.size // struct.calcsize(code)
        flat = np.array(struct.unpack(f">{n * self.repeat}{code}", self.payload[: self.size * self.repeat]))
        if self.type in _FIXED_POINT:
            flat = flat / _FIXED_POINT[self.type]
        return flat.reshape(self.repeat, n) if n > 1 else flat


def parse(data: bytes) -> list[Item]:
    out, pos = [], 0
    while pos + 8 <= len(data):
        key = data[pos:pos + 4]
        type_, size, repeat = data[pos + 4:pos + 5], data[pos + 5], struct.unpack(">H", data[pos + 6:pos + 8])[0]
        length = size * repeat
        padded = (length + 3) & ~3
        payload = data[pos + 8:pos + 8 + length]
        if len(payload) < length or not key.isalnum():
            break
        children = parse(payload) if type_ == b"\x00" else []
        out.append(Item(key.decode("latin-1"), type_, size, repeat, payload, children))
        pos += 8 + padded
    return out


@dataclass
class GpsSample:
    utc: dt.datetime
    lat_deg: float
    lon_deg: float
    alt_m: float
    speed_2d_mps: float
    speed_3d_mps: float
    fix: int  # 0 none, 2 2-D, 3 3-D
    dop: float


def _streams(items: list[Item]):
    for item in items:
        if item.key == "DEVC":
            for strm in item.children:
                if strm.key == "STRM":
                    yield strm.children


def _utc(text: str) -> dt.datetime:
    return dt.datetime.strptime(text.strip()[:16], "%y%m%d%H%M%S.%f").replace(tzinfo=dt.timezone.utc)


def gps_samples(payload: bytes, duration_s: float) -> list[GpsSample]:
    """GPS samples of one 'gpmd' sample, timed evenly over its ``duration_s`` from GPSU."""
    out = []
    for strm in _streams(parse(payload)):
        keys = {i.key: i for i in strm}
        if "GPS5" not in keys:
            continue
        scal = np.asarray(keys["SCAL"].values(), float).ravel() if "SCAL" in keys else np.ones(5)
        values = np.atleast_2d(keys["GPS5"].values()).astype(float) / scal
        start = _utc(keys["GPSU"].values()) if "GPSU" in keys else None
        fix = int(np.asarray(keys["GPSF"].values()).ravel()[0]) if "GPSF" in keys else 3
        dop = float(np.asarray(keys["GPSP"].values()).ravel()[0]) / 100.0 if "GPSP" in keys else 99.99
        n = len(values)
        for k, (lat, lon, alt, s2, s3) in enumerate(values):
            utc = start + dt.timedelta(seconds=duration_s * k / n) if start else None
            out.append(GpsSample(utc, lat, lon, alt, s2, s3, fix, dop))
    return out


def magnetometer(payload: bytes) -> tuple[np.ndarray, str]:
    """MAGN samples (n, 3) in microtesla, and the axis order string (ORIN) if given."""
    for strm in _streams(parse(payload)):
        keys = {i.key: i for i in strm}
        if "MAGN" in keys:
            scal = float(np.asarray(keys["SCAL"].values()).ravel()[0]) if "SCAL" in keys else 1.0
            orin = keys["ORIN"].values() if "ORIN" in keys else "XYZ"
            return np.atleast_2d(keys["MAGN"].values()).astype(float) / scal, orin
    return np.zeros((0, 3)), "XYZ"
