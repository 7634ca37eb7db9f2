"""Seeded fuzzing of the NMEA reader (:class:`firmware_bridge.nmea.reader.NmeaReader`) and of the
GPS adapter behind it (:class:`edge.adapters.gps.GpsAdapter`, the conversion to ENU).

Inputs: a stream of valid receiver epochs (GGA, RMC, VTG, GSA, GSV, GST, HDT, ZDA with random
plausible values), one to three of its sentences mutated: a field replaced by an absurd number
(quality 99, -5 satellites, 400 digits, 720 deg, 999.9, 60.5 minutes, ...), a run of one digit
inserted (an even-length run leaves the XOR checksum as it was), a field emptied, dropped or
doubled, the talker changed, random printable text or random bytes in a field, truncation. The
checksum is then recomputed (usually) so that the sentence passes framing and reaches the field
checks; the stream is fed in random chunk sizes, sometimes behind a burst of false binary
headers.

- crash: any exception escaping ``NmeaReader.feed``, ``flush`` or ``take_fixes`` (the reader has
  no error type for its input: it counts what it refuses), or ``GpsAdapter.reading``;
- hang: one input over :data:`HANG_S` seconds (measured);
- wrong accept: a sentence returned with a numeric field outside the ranges of
  ``firmware_bridge.nmea.sentences`` (or non-finite), a fix with ``has_fix`` and any field
  outside them or half a position, or an adapter reading with a non-finite position, sigma or
  motion.

``python -m edge_tools.faults.nmea --seed 1 --budget 60`` runs it longer; ``--throughput`` prints
the framer's speed on crafted bytes (issue 14, item 6: 45 KB of ``D3 03 FF``, false UBX
headers), random bytes and a real NMEA recording, against a 115200-baud line's 11.5 kB/s.
"""

from __future__ import annotations

import dataclasses
import math
import random
import time

from edge.adapters.gps import GpsAdapter
from edge.geodesy import Datum
from edge.loop.config import GpsConfig
from firmware_bridge.nmea import sentences as nm
from firmware_bridge.nmea.checksum import frame_sentence, nmea_checksum
from firmware_bridge.nmea.fix import GpsFix
from firmware_bridge.nmea.framing import NmeaFramer
from firmware_bridge.nmea.reader import NmeaReader

from .report import FuzzReport, fuzz_main

HANG_S = 2.0
EPOCHS = 3                       # receiver epochs in each input stream

RANGES: dict[str, tuple[float, float]] = {
    "lat_deg": (-90.0, 90.0), "lon_deg": (-180.0, 180.0),
    "alt_msl_m": nm.ALT_RANGE_M, "geoid_sep_m": (-nm.GEOID_SEP_MAX_M, nm.GEOID_SEP_MAX_M),
    "quality": (0, nm.MAX_QUALITY), "satellites": (0, nm.MAX_SATELLITES),
    "satellites_in_view": (0, 8 * nm.MAX_SATELLITES),   # a fix sums the GSV of every talker and signal
    "hdop": (1e-9, nm.MAX_DOP), "pdop": (1e-9, nm.MAX_DOP), "vdop": (1e-9, nm.MAX_DOP),
    "dgps_age_s": (0.0, nm.DGPS_AGE_MAX_S), "speed_mps": (0.0, nm.SPEED_MAX_MPS),
    "course_deg": (0.0, 359.999999), "course_mag_deg": (0.0, 359.999999), "heading_deg": (0.0, 359.999999),
    "mag_var_deg": (-nm.MAG_VAR_MAX_DEG, nm.MAG_VAR_MAX_DEG),
    "rms_m": (0.0, nm.SIGMA_MAX_M), "semi_major_m": (0.0, nm.SIGMA_MAX_M), "semi_minor_m": (0.0, nm.SIGMA_MAX_M),
    "sigma_lat_m": (0.0, nm.SIGMA_MAX_M), "sigma_lon_m": (0.0, nm.SIGMA_MAX_M), "sigma_alt_m": (0.0, nm.SIGMA_MAX_M),
    "orientation_deg": (-360.0, 360.0), "fix_type": (1, 3), "system_id": (0, 15),
    "total_messages": (1, 9), "message_number": (1, 9), "zone_hours": (-13, 13), "zone_minutes": (0, 59),
    "prn": (0, 999), "elevation_deg": (-90.0, 90.0), "azimuth_deg": (0.0, 360.0), "snr_dbhz": (0.0, 99.0),
}

ABSURD = ("99", "9", "-1", "-5", "100", "9" * 400, "-" + "9" * 400, "0" * 300 + "1", "1" + "0" * 30, "720",
          "360.0001", "-0.5", "999.9", "99999.9", "100.00", "25000", "-1001", "121", "3601", "151", "293.7",
          "60.5", "9160.000", "18100.000", "4860.5", "012345.678", "0.0", "1e5", "inf", "nan", "-inf", "0x10",
          "1_0", "+", "-", ".", "..1", "½", "٣")
FIELD_CHARS = "0123456789.,-+*$!NSEWAVMKT "


def _ddmm(value: float, degree_digits: int) -> tuple[str, str]:
    hemi = ("N", "S") if degree_digits == 2 else ("E", "W")
    a = abs(value)
    d = int(a)
    return f"{d:0{degree_digits}d}{(a - d) * 60:07.4f}", hemi[value < 0]


def base_epochs(rng: random.Random, n: int = EPOCHS) -> list[str]:
    """Sentence bodies (between '$' and '*') of ``n`` valid epochs with random plausible values."""
    lat, lon = rng.uniform(-89, 89), rng.uniform(-179, 179)
    talker = rng.choice(("GP", "GN", "GL"))
    t0 = rng.randrange(86400 - n - 1)
    out = []
    for k in range(n):
        s = t0 + k
        hms = f"{s // 3600:02d}{s // 60 % 60:02d}{s % 60:02d}.{rng.randrange(100):02d}"
        la, lah = _ddmm(lat + k * 1e-5, 2)
        lo, loh = _ddmm(lon + k * 1e-5, 3)
        q, sats, hdop = rng.choice((1, 1, 2, 4, 5, 0)), rng.randrange(0, 40), rng.uniform(0.5, 20)
        alt, sep = rng.uniform(-400, 4000), rng.uniform(-100, 80)
        knots, course = rng.uniform(0, 60), rng.uniform(0, 359.9)
        status = "A" if q else "V"
        date = f"{rng.randrange(1, 29):02d}{rng.randrange(1, 13):02d}{rng.randrange(100):02d}"
        out += [
            f"{talker}GGA,{hms},{la},{lah},{lo},{loh},{q},{sats:02d},{hdop:.1f},{alt:.1f},M,{sep:.1f},M,,",
            f"{talker}GSA,A,3,04,05,09,12,24,,,,,,,,{hdop * 1.5:.1f},{hdop:.1f},{hdop * 1.2:.1f}",
            f"{talker}RMC,{hms},{status},{la},{lah},{lo},{loh},{knots:.3f},{course:.2f},{date},"
            f"{rng.uniform(0, 20):.1f},{rng.choice('EW')},A",
            f"{talker}VTG,{course:.2f},T,{course:.2f},M,{knots:.3f},N,{knots * 1.852:.3f},K,A",
            f"GPGSV,2,{k % 2 + 1},08,04,{rng.randrange(91)},{rng.randrange(360):03d},{rng.randrange(60)},"
            f"05,45,120,40,09,12,300,,12,80,010,45",
            f"{talker}GST,{hms},1.2,{rng.uniform(0, 30):.1f},2.0,{rng.uniform(-50, 180):.1f},"
            f"{rng.uniform(0, 30):.1f},{rng.uniform(0, 30):.1f},{rng.uniform(0, 60):.1f}",
            f"{talker}HDT,{rng.uniform(0, 359.9):.2f},T",
            f"GPZDA,{hms},{date[:2]},{date[2:4]},20{date[4:]},00,00",
        ]
    return out


def mutate(body: str, rng: random.Random) -> tuple[str, str, bool]:
    """One seeded mutation of a sentence body: (what was done, the new body, whether its checksum
    is to be recomputed)."""
    fields = body.split(",")
    i = rng.randrange(1, len(fields)) if len(fields) > 1 else 0
    kind = rng.choice(("absurd", "absurd", "absurd", "digits", "digits", "empty", "drop", "double", "talker",
                       "text", "bytes", "truncate"))
    recompute = rng.random() < 0.9
    if kind == "absurd":
        fields[i] = rng.choice(ABSURD)
    elif kind == "digits":          # an even-length run of one digit: the XOR checksum is unchanged
        run = rng.choice("0123456789") * rng.choice((2, 2, 4, 10, 400))
        at = rng.randrange(len(fields[i]) + 1)
        fields[i] = fields[i][:at] + run + fields[i][at:]
        recompute = rng.random() < 0.5
    elif kind == "empty":
        fields[i] = ""
    elif kind == "drop":
        del fields[i]
    elif kind == "double":
        fields.insert(i, fields[i])
    elif kind == "talker":
        fields[0] = rng.choice(("GP", "GN", "GL", "GA", "GB", "BD", "P", "gp", "G")) + fields[0][2:]
    elif kind == "text":
        fields[i] = "".join(rng.choice(FIELD_CHARS) for _ in range(rng.randrange(1, 12)))
    elif kind == "bytes":
        fields[i] = rng.randbytes(rng.randrange(1, 6)).decode("latin-1")
    else:
        text = ",".join(fields)
        cut = rng.randrange(len(text) + 1)
        return f"truncated at {cut}", text[:cut], recompute
    return f"{kind} in field {i}", ",".join(fields), recompute


def _frame(body: str, recompute: bool, original: str) -> bytes:
    """The mutated sentence with its checksum recomputed (it passes framing) or the original's kept."""
    raw = body.encode("utf-8", "surrogateescape")
    checksum = nmea_checksum(raw if recompute else original.encode("ascii"))
    return b"$" + raw + f"*{checksum:02X}\r\n".encode()


def _out_of_range(name: str, value) -> bool:
    if name not in RANGES or value is None or isinstance(value, (str, bool, tuple)):
        return False
    if not isinstance(value, (int, float)) or not math.isfinite(value):
        return True
    lo, hi = RANGES[name]
    return not lo <= value <= hi


def wrong_sentence(s) -> str | None:
    """Why a sentence the reader returned should have been refused, or None."""
    for f in dataclasses.fields(s):
        value = getattr(s, f.name)
        if _out_of_range(f.name, value):
            return f"{s.kind}.{f.name} = {value!r}"
        if f.name == "satellites" and isinstance(value, tuple):
            for sat in value:
                for g in dataclasses.fields(sat):
                    if _out_of_range(g.name, getattr(sat, g.name)):
                        return f"{s.kind} satellite {g.name} = {getattr(sat, g.name)!r}"
    if isinstance(s, (nm.GGA, nm.RMC)) and (s.lat_deg is None) != (s.lon_deg is None):
        return f"{s.kind} with half a position"
    return None


def wrong_fix(fix: GpsFix) -> str | None:
    """Why a fix marked valid should not be, or None."""
    if not fix.has_fix:
        return None
    if fix.lat_deg is None or fix.lon_deg is None:
        return "has_fix with half a position"
    for name in RANGES:
        value = getattr(fix, name, None)
        if _out_of_range(name, value):
            return f"has_fix with {name} = {value!r}"
    return None


def wrong_reading(reading) -> str | None:
    """Why the adapter's reading of a fix would poison the filter, or None."""
    values = [reading.east_m, reading.north_m, reading.sigma_m]
    if reading.position is not None:
        values += list(reading.position.z) + list(reading.position.r.ravel())
    if reading.motion is not None:
        values += list(reading.motion.z) + list(reading.motion.r.ravel())
    bad = [v for v in values if v is not None and not math.isfinite(float(v))]
    return f"a non-finite value in the reading: {bad[:3]}" if bad else None


def _chunks(data: bytes, rng: random.Random) -> list[bytes]:
    out, pos = [], 0
    while pos < len(data):
        n = rng.choice((1, 7, 64, 300, 4096))
        out.append(data[pos : pos + n])
        pos += n
    return out


def fuzz(seed: int, budget_s: float) -> FuzzReport:
    """Mutate valid NMEA streams with ``seed`` until ``budget_s`` has passed; judge each."""
    report = FuzzReport("nmea", seed)
    rng = random.Random(seed)
    began = time.monotonic()
    gps_cfg = GpsConfig()
    while time.monotonic() - began < budget_s:
        bodies = base_epochs(rng)
        mutated: dict[int, tuple[str, bool]] = {}
        what = []
        for _ in range(rng.choice((1, 1, 2, 3))):
            i = rng.randrange(len(bodies))
            done, body, recompute = mutate(mutated.get(i, (bodies[i],))[0], rng)
            what.append(f"{bodies[i][:5]} {done}")
            mutated[i] = (body, recompute and mutated.get(i, (None, True))[1])
        stream = b"".join(_frame(*mutated[i], body) if i in mutated else frame_sentence(body)
                          for i, body in enumerate(bodies))
        if rng.random() < 0.05:
            stream = rng.choice((b"\xd3\x03\xff", b"\xb5\x62\x01\x07\xff\x1f")) * rng.randrange(10, 400) + stream
        what = "; ".join(what)
        report.inputs += 1
        t = time.monotonic()
        reader = NmeaReader()
        adapter = GpsAdapter(Datum(0.0, 0.0, 0.0), gps_cfg)
        try:
            sentences, fixes = [], []
            for k, chunk in enumerate(_chunks(stream, rng)):
                sentences += reader.feed(chunk, float(k))
                fixes += reader.take_fixes()
            sentences += reader.flush()
            fixes += reader.take_fixes()
            readings = [adapter.reading(f, f.t_mono or 0.0) for f in fixes]
        except Exception as exc:  # the reader and the adapter refuse and count; they never raise
            report.fail("crashes", stream, f"{what}: {type(exc).__name__}: {exc}")
            continue
        bad = (next(filter(None, map(wrong_sentence, sentences)), None)
               or next(filter(None, map(wrong_fix, fixes)), None)
               or next(filter(None, map(wrong_reading, readings)), None))
        if bad:
            report.fail("wrong_accepts", stream, f"{what}: {bad}")
        if time.monotonic() - t > HANG_S:
            report.fail("hangs", stream, f"{what}: {time.monotonic() - t:.1f} s")
    report.seconds = time.monotonic() - began
    return report


def throughput(chunk: int = 4096, repeats: int = 3) -> dict[str, float]:
    """The framer's best speed (kB/s) of ``repeats`` runs on each kind of input, fed in chunks."""
    from edge_tools.paths import shared_data_dir

    rng = random.Random(1)
    real = shared_data_dir() / "nmea" / "gpsd" / "bu353s4.log"
    inputs = {
        "D3 03 FF x15000 (45 KB)": b"\xd3\x03\xff" * 15000,
        "B5 62 01 07 FF 1F x7500 (45 KB)": b"\xb5\x62\x01\x07\xff\x1f" * 7500,
        "random bytes (1 MB)": rng.randbytes(1 << 20),
        "NMEA (bu353s4.log x 64)": (real.read_bytes() if real.is_file()
                                    else b"".join(map(frame_sentence, base_epochs(rng)))) * 64,
    }
    out = {}
    for name, data in inputs.items():
        best = 0.0
        for _ in range(repeats):
            framer, t = NmeaFramer(), time.perf_counter()
            for i in range(0, len(data), chunk):
                framer.feed(data[i : i + chunk])
            framer.flush()
            best = max(best, len(data) / (time.perf_counter() - t) / 1e3)
        out[name] = round(best, 1)
    return out


def main(argv=None) -> int:
    return fuzz_main(__doc__.splitlines()[0], fuzz, argv, {"--throughput": (
        {"action": "store_true", "help": "print the framer's speed (kB/s) instead"}, lambda _: throughput())})


if __name__ == "__main__":
    raise SystemExit(main())
