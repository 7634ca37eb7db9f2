"""Write the project's own NMEA sample recordings (tests/data/nmea/).

    python scripts/make_test_recordings.py

* ``koganei-walk.nmea``: 3 minutes of a wheelchair robot's walk near the paper's site,
  1 Hz, as ``edge nmea serve`` would send it (GGA, RMC, VTG, GSA, GST, HDT).
* ``koganei-walk-damaged.nmea``: the same bytes after a rough serial line: binary
  noise, sentences cut short, flipped bits (bad checksums), lower-case checksums,
  proprietary sentences, a u-blox UBX frame with a '$' in its payload, an RTCM 3 frame,
  a line that never ends, bare CR line ends and a lost GGA time.

Deterministic (fixed seed). The tests count their sentences independently.
"""

from __future__ import annotations

import datetime as dt
import math
import random
import struct
from pathlib import Path

from firmware_bridge.nmea.checksum import nmea_checksum
from firmware_bridge.nmea.encode import encode_epoch
from firmware_bridge.nmea.fix import GpsFix

OUT = Path(__file__).resolve().parent.parent / "tests" / "data" / "nmea"
START = dt.datetime(2026, 12, 13, 2, 0, 0, tzinfo=dt.timezone.utc)
LAT0, LON0 = 35.7100, 139.5200


def walk(seconds: int = 180) -> list[GpsFix]:
    rng = random.Random(42)
    fixes, east, north, heading = [], 0.0, 0.0, 80.0
    m_per_deg_lat = 111_000.0
    m_per_deg_lon = m_per_deg_lat * math.cos(math.radians(LAT0))
    for k in range(seconds):
        speed = 0.0 if 60 <= k < 75 else 1.2  # a stop at a crossing
        heading = (heading + (2.0 if 100 <= k < 145 else 0.0)) % 360
        east += speed * math.sin(math.radians(heading))
        north += speed * math.cos(math.radians(heading))
        fixes.append(
            GpsFix(
                utc=START + dt.timedelta(seconds=k),
                lat_deg=LAT0 + (north + rng.gauss(0, 2.5)) / m_per_deg_lat,
                lon_deg=LON0 + (east + rng.gauss(0, 2.5)) / m_per_deg_lon,
                alt_msl_m=58.0 + rng.gauss(0, 1.0),
                geoid_sep_m=36.7,
                quality=1,
                satellites=rng.randint(7, 11),
                hdop=round(rng.uniform(0.8, 1.6), 2),
                pdop=round(rng.uniform(1.4, 2.4), 2),
                vdop=round(rng.uniform(1.0, 1.9), 2),
                speed_mps=speed,
                course_deg=heading if speed else None,
                heading_deg=heading,
                sigma_lat_m=2.5,
                sigma_lon_m=3.1,
                sigma_alt_m=4.8,
                mag_var_deg=-7.6,
            )
        )
    return fixes


def _ubx_frame_with_dollar() -> bytes:
    payload = b"$GPGGA,fake" + bytes(range(8))
    body = bytes([0x01, 0x07]) + struct.pack("<H", len(payload)) + payload
    a = b = 0
    for byte in body:
        a = (a + byte) & 0xFF
        b = (b + a) & 0xFF
    return b"\xb5\x62" + body + bytes([a, b])


def _rtcm3_frame() -> bytes:
    payload = bytes([0x3E, 0xD0, 0x00, 0x03]) + bytes(15)
    head = bytes([0xD3, (len(payload) >> 8) & 0x03, len(payload) & 0xFF])
    crc = 0
    for byte in head + payload:
        crc ^= byte << 16
        for _ in range(8):
            crc <<= 1
            if crc & 0x1000000:
                crc ^= 0x1864CFB
    return head + payload + (crc & 0xFFFFFF).to_bytes(3, "big")


def damage(epochs: list[list[bytes]]) -> bytes:
    rng = random.Random(7)
    out = bytearray()
    for k, sentences in enumerate(epochs):
        for s in sentences:
            roll = rng.random()
            if roll < 0.03:  # cut short: the next sentence starts in the middle
                out += s[: rng.randint(8, len(s) - 6)]
            elif roll < 0.06:  # one flipped bit in the body
                body = bytearray(s)
                i = rng.randint(7, len(s) - 6)
                body[i] ^= 0x04
                out += bytes(body)
            elif roll < 0.09:  # lower-case checksum
                star = s.rindex(b"*")
                out += s[: star + 1] + s[star + 1 : star + 3].lower() + b"\r\n"
            elif roll < 0.11:  # bare CR line end
                out += s[:-2] + b"\r"
            else:
                out += s
        if k % 20 == 3:
            out += bytes(rng.randrange(256) for _ in range(rng.randint(5, 40)))  # line noise
        if k % 30 == 5:
            body = f"PUBX,00,{k:06d},,,,"
            out += f"${body}*{nmea_checksum(body):02X}\r\n".encode()
        if k == 40:
            out += _ubx_frame_with_dollar()
        if k == 50:
            out += _rtcm3_frame()
        if k == 90:
            out += b"$GPTXT,01,01,02," + b"A" * 1500 + b"\r\n"  # never a valid sentence
        if k == 120:
            body = "GPGGA,,3542.6,N,13931.2,E,0,00,99.9,,M,,M,,"
            out += f"${body}*{nmea_checksum(body):02X}\r\n".encode()
    return bytes(out)


def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    epochs = [encode_epoch(fix, talker="GN") for fix in walk()]
    (OUT / "koganei-walk.nmea").write_bytes(b"".join(b"".join(e) for e in epochs))
    (OUT / "koganei-walk-damaged.nmea").write_bytes(damage(epochs))
    print(f"wrote {len(epochs)} epochs to {OUT}")


if __name__ == "__main__":
    main()
