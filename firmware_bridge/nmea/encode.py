"""Encode a ``GpsFix`` as the NMEA 0183 sentences a GPS receiver would send.

Every sentence is at most 82 characters including '$' and CR LF, with an upper-case
checksum. Latitude and longitude are written with seven decimals of minutes
(about 0.2 mm) and lose decimals only where a sentence would otherwise exceed 82.

Sentences are always sent in ``SENTENCE_ORDER``: GGA, RMC and VTG first and back to
back, because ArduPilot publishes a fix only when its RMC, GGA and VTG arrive within
150 ms of each other.

No fix looks like no fix, as a receiver sends it: an epoch of quality 0 (or, without a GGA,
RMC status V) has empty position, altitude, speed and course fields, 00 satellites, RMC
status V, GSA fix type 1 and no GST; gpsd and ROS read a GGA that keeps a position as a fix.
HDT (a heading, not a position) is still sent.

``DEFAULT_SENTENCES`` (what ``edge run`` and ``edge nmea serve`` send unless told otherwise)
leaves out GST: with HDT, gpsd 3.22 writes invalid JSON in every ATT report (docs/autopilot.md).
"""

from __future__ import annotations

import datetime as dt
import math

from .checksum import MAX_SENTENCE_LEN, frame_sentence
from .fix import GpsFix
from .sentences import KMH_MPS, KNOT_MPS

SENTENCE_ORDER = ("GGA", "RMC", "VTG", "GSA", "GST", "HDT")
DEFAULT_SENTENCES = ("GGA", "RMC", "VTG", "GSA", "HDT")
"""The output default: everything ArduPilot decodes (GGA, RMC, VTG, HDT) plus GSA for gpsd's DOPs;
not GST, which with HDT breaks gpsd 3.22's ATT reports."""
TALKERS = ("GP", "GN")

MODE_FOR_QUALITY = {0: "N", 1: "A", 2: "D", 3: "P", 4: "R", 5: "F", 6: "E", 7: "M", 8: "S"}
"""RMC/VTG mode letter (NMEA 2.3) for each GGA fix quality."""


class EncodeError(ValueError):
    """A fix that cannot be written as a valid sentence."""


def _num(value: float | None, decimals: int) -> str:
    if value is None:
        return ""
    if not math.isfinite(value):
        raise EncodeError(f"non-finite value {value}")
    text = f"{value:.{decimals}f}"
    if text.startswith("-") and float(text) == 0.0:
        text = text[1:]
    return text


def _coordinate(value: float | None, degree_digits: int, decimals: int, hemis: str) -> tuple[str, str]:
    """Signed degrees to ('ddmm.mmmmmmm', 'N') with exact carrying of rounded minutes."""
    if value is None:
        return "", ""
    limit = 90.0 if degree_digits == 2 else 180.0
    if not math.isfinite(value) or abs(value) > limit:
        raise EncodeError(f"coordinate {value} outside +-{limit:g} degrees")
    scale = 10**decimals
    units = round(abs(value) * 60 * scale)  # in 1/scale minutes
    degrees, minute_units = divmod(units, 60 * scale)
    minutes, frac = divmod(minute_units, scale)
    text = f"{degrees:0{degree_digits}d}{minutes:02d}"
    if decimals:
        text += f".{frac:0{decimals}d}"
    return text, hemis[0] if value >= 0 or units == 0 else hemis[1]


def _hhmmss(utc: dt.datetime) -> str:
    utc = utc.astimezone(dt.timezone.utc) if utc.tzinfo else utc
    centis = round(utc.microsecond / 10_000)
    base = utc.replace(microsecond=0) + dt.timedelta(seconds=centis // 100)
    return f"{base:%H%M%S}.{centis % 100:02d}"


def _ddmmyy(utc: dt.datetime) -> str:
    utc = utc.astimezone(dt.timezone.utc) if utc.tzinfo else utc
    centis = round(utc.microsecond / 10_000)
    day = (utc.replace(microsecond=0) + dt.timedelta(seconds=centis // 100)).date()
    return f"{day:%d%m%y}"


def _quality(fix: GpsFix) -> int:
    """GGA quality to send: the fix's own, or, for an epoch that had no GGA, 1 only if
    its RMC said valid ('A') and it has a position."""
    if fix.quality is not None:
        return fix.quality
    return 1 if fix.has_fix else 0


def _bearing(value: float | None, decimals: int) -> str:
    """An angle in [0, 360) as text; 359.996 becomes 0.00, not 360.00."""
    if value is None:
        return ""
    text = _num(value % 360.0, decimals)
    return _num(0.0, decimals) if float(text) >= 360.0 else text


def _require_time(fix: GpsFix) -> dt.datetime:
    if fix.utc is None:
        raise EncodeError("a fix needs a UTC time to be sent")
    return fix.utc


def _position(fix: GpsFix, decimals: int) -> tuple[str, str, str, str]:
    """Latitude, N/S, longitude, E/W; all empty for an epoch without a fix."""
    if _quality(fix) == 0:
        return "", "", "", ""
    return (*_coordinate(fix.lat_deg, 2, decimals, "NS"), *_coordinate(fix.lon_deg, 3, decimals, "EW"))


def _gga(fix: GpsFix, talker: str, decimals: int) -> str:
    lat, ns, lon, ew = _position(fix, decimals)
    fixed = _quality(fix) > 0
    if not fixed:
        sats = "00"
    else:
        sats = "" if fix.satellites is None else f"{min(max(fix.satellites, 0), 99):02d}"
    return ",".join(
        [
            f"{talker}GGA",
            _hhmmss(_require_time(fix)),
            lat,
            ns,
            lon,
            ew,
            str(_quality(fix)),
            sats,
            _num(fix.hdop, 2),
            _num(fix.alt_msl_m if fixed else None, 2),
            "M",
            _num(fix.geoid_sep_m if fixed else None, 1),
            "M",
            "",
            "",
        ]
    )


def _rmc(fix: GpsFix, talker: str, decimals: int) -> str:
    lat, ns, lon, ew = _position(fix, decimals)
    quality = _quality(fix)
    utc = _require_time(fix)
    fixed = quality > 0
    knots = None if fix.speed_mps is None or not fixed else fix.speed_mps / KNOT_MPS
    var = fix.mag_var_deg if fixed else None
    return ",".join(
        [
            f"{talker}RMC",
            _hhmmss(utc),
            "A" if quality > 0 else "V",
            lat,
            ns,
            lon,
            ew,
            _num(knots, 3),
            _bearing(fix.course_deg if fixed else None, 2),
            _ddmmyy(utc),
            _num(None if var is None else abs(var), 1),
            "" if var is None else ("E" if var >= 0 else "W"),
            MODE_FOR_QUALITY.get(quality, "A"),
        ]
    )


def _vtg(fix: GpsFix, talker: str, decimals: int) -> str:
    fixed = _quality(fix) > 0
    course = fix.course_deg if fixed else None
    course_mag = None
    if course is not None and fix.mag_var_deg is not None:
        course_mag = course - fix.mag_var_deg
    speed = fix.speed_mps if fixed else None
    return ",".join(
        [
            f"{talker}VTG",
            _bearing(course, 2),
            "T",
            _bearing(course_mag, 2),
            "M",
            _num(None if speed is None else speed / KNOT_MPS, 3),
            "N",
            _num(None if speed is None else speed / KMH_MPS, 3),
            "K",
            MODE_FOR_QUALITY.get(_quality(fix), "A"),
        ]
    )


def _gsa(fix: GpsFix, talker: str, decimals: int) -> str:
    if _quality(fix) == 0:
        fix_type = 1
    elif fix.fix_type is not None:
        fix_type = fix.fix_type
    else:
        fix_type = 3 if fix.alt_msl_m is not None else 2
    return ",".join(
        [f"{talker}GSA", "A", str(fix_type)]
        + [""] * 12
        + [_num(fix.pdop, 2), _num(fix.hdop, 2), _num(fix.vdop, 2)]
    )


def _gst(fix: GpsFix, talker: str, decimals: int) -> str | None:
    slat, slon = fix.sigma_lat_m, fix.sigma_lon_m
    if (slat is None and slon is None and fix.rms_m is None) or _quality(fix) == 0:
        return None
    major, minor, orient = fix.semi_major_m, fix.semi_minor_m, fix.orientation_deg
    if major is None and slat is not None and slon is not None:
        major, minor = max(slat, slon), min(slat, slon)
        orient = 0.0 if slat >= slon else 90.0
    return ",".join(
        [
            f"{talker}GST",
            _hhmmss(_require_time(fix)),
            _num(fix.rms_m, 2),
            _num(major, 2),
            _num(minor, 2),
            _num(orient, 1),
            _num(slat, 2),
            _num(slon, 2),
            _num(fix.sigma_alt_m, 2),
        ]
    )


def _hdt(fix: GpsFix, talker: str, decimals: int) -> str | None:
    if fix.heading_deg is None:
        return None
    return ",".join([f"{talker}HDT", _bearing(fix.heading_deg, 2), "T"])


_ENCODERS = {"GGA": _gga, "RMC": _rmc, "VTG": _vtg, "GSA": _gsa, "GST": _gst, "HDT": _hdt}


def validate_sentence_set(sentences) -> tuple[str, ...]:
    """Normalise a configured set of sentence types into ``SENTENCE_ORDER``."""
    wanted = {s.strip().upper() for s in sentences if s.strip()}
    unknown = wanted - set(SENTENCE_ORDER)
    if unknown:
        raise ValueError(
            f"cannot emit {sorted(unknown)}; choose from {', '.join(SENTENCE_ORDER)}"
        )
    if not wanted:
        raise ValueError("no sentences to emit")
    return tuple(s for s in SENTENCE_ORDER if s in wanted)


def encode_sentence(kind: str, fix: GpsFix, talker: str = "GN") -> bytes | None:
    """One sentence of type ``kind`` for ``fix``; None when the fix lacks its data
    (GST without sigmas or without a fix, HDT without heading)."""
    if talker not in TALKERS:
        raise ValueError(f"talker must be one of {TALKERS}")
    encoder = _ENCODERS[kind]
    for decimals in (7, 6, 5, 4):
        body = encoder(fix, talker, decimals)
        if body is None:
            return None
        sentence = frame_sentence(body)
        if len(sentence) <= MAX_SENTENCE_LEN:
            return sentence
    raise EncodeError(f"{kind} does not fit in {MAX_SENTENCE_LEN} characters: {sentence!r}")


def encode_epoch(fix: GpsFix, sentences=SENTENCE_ORDER, talker: str = "GN") -> list[bytes]:
    """The sentences of ``sentences`` (default: every type) for one epoch, in ``SENTENCE_ORDER``."""
    out = []
    for kind in validate_sentence_set(sentences):
        sentence = encode_sentence(kind, fix, talker)
        if sentence is not None:
            out.append(sentence)
    return out
