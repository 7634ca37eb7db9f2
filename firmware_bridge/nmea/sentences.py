"""Typed NMEA 0183 sentences with named fields in SI units.

Units: degrees (latitude north positive, longitude east positive, courses and headings
clockwise from true north unless the field name says magnetic), metres, metres per
second, seconds. An empty field is None. ``parse_frame`` turns a checksummed
``Frame`` into one of these records or raises ``MalformedSentence``.

Every numeric field is range-checked here, because a checksum proves little: an
even-length run of one digit leaves the XOR unchanged. The rule per field:

* **Refused** (``OutOfRange``, the whole sentence is rejected and counted, its field
  named): latitude beyond 90 deg, longitude beyond 180 deg, minutes of 60 or more, more
  than 2 (latitude) or 3 (longitude) degree digits;
  GGA quality outside 0-8 (NMEA 0183 4.x); satellites in use or in view outside 0-99
  (the field's two digits: a multi-GNSS ``GN`` solution already reports 40 and more);
  HDOP, PDOP, VDOP above 99.99 or negative; altitude above MSL outside -1000..20000 m
  (a robot on the ground: the Dead Sea shore is -430 m, Everest 8849 m); geoid
  separation outside +-120 m (EGM96 spans -106..+85 m); DGPS age outside 0-3600 s;
  speed (knots and km/h alike, converted) outside 0-150 m/s; course, magnetic course
  and heading outside [0, 360] (360 itself is read as 0); magnetic variation beyond
  180 deg (other than the placeholder below); GST sigmas and RMS negative or above
  1e7 m, its ellipse orientation beyond +-360 deg (receivers send negative ones);
  GSA fix type outside 1-3, satellite numbers outside 1-999, system id outside 0-15;
  GSV message counts outside 1-9 or a number beyond the total, elevation beyond
  +-90 deg, azimuth outside [0, 360], SNR outside 0-99 dB-Hz; ZDA zone outside
  +-13 h, zone minutes outside 0-59; times and dates that are not on the calendar.
  Any non-finite number (a 400-digit run reads as infinity) is out of range.
* **Absent** (the field becomes None, the sentence is kept): a DOP of exactly 0
  (receivers without a solution send ``0.00``), a magnetic variation of 999 or more
  (``999.9``, a receiver's "unknown"), and the coordinates of a sentence that itself
  says it has no fix (GGA quality 0, RMC status other than 'A'), where receivers put
  placeholders such as ``36000.0000``.
* **Half a position** (latitude without longitude or the reverse) is refused
  (``HalfPosition``) in a sentence that claims a fix, and dropped (both None) in one
  that does not: a position is both coordinates or none.
"""

from __future__ import annotations

import datetime as dt
import math
import re
from dataclasses import dataclass

from .framing import Frame

KNOT_MPS = 1852.0 / 3600.0
KMH_MPS = 1000.0 / 3600.0

# Plausibility limits (see the module docstring). Units in the names.
MAX_QUALITY = 8
MAX_SATELLITES = 99
MAX_DOP = 99.99
ALT_RANGE_M = (-1000.0, 20000.0)
GEOID_SEP_MAX_M = 120.0
DGPS_AGE_MAX_S = 3600.0
SPEED_MAX_MPS = 150.0
MAG_VAR_MAX_DEG = 180.0
MAG_VAR_PLACEHOLDER_DEG = 999.0
SIGMA_MAX_M = 1e7


class MalformedSentence(ValueError):
    """A sentence with a valid checksum whose fields cannot be read. ``field`` names the
    field (None where the sentence as a whole is at fault); ``reason`` is one of
    'syntax', 'out_of_range', 'half_position'."""

    reason = "syntax"

    def __init__(self, message: str, field: str | None = None):
        super().__init__(message)
        self.field = field


class OutOfRange(MalformedSentence):
    """A number that reads but lies outside its field's plausible range (or is not finite)."""

    reason = "out_of_range"


class HalfPosition(MalformedSentence):
    """A sentence claiming a fix with a latitude but no longitude, or the reverse."""

    reason = "half_position"


@dataclass(frozen=True, kw_only=True)
class Sentence:
    """Fields every sentence carries: talker, host arrival time and raw text."""

    talker: str
    t_mono: float | None = None
    raw: bytes = b""

    kind = "?"


@dataclass(frozen=True, kw_only=True)
class GGA(Sentence):
    """Fix data. ``quality``: 0 invalid, 1 GPS, 2 DGPS, 3 PPS, 4 RTK fixed,
    5 RTK float, 6 estimated (dead reckoning), 7 manual, 8 simulation."""

    kind = "GGA"
    time: dt.time | None
    lat_deg: float | None
    lon_deg: float | None
    quality: int
    satellites: int | None
    hdop: float | None
    alt_msl_m: float | None
    geoid_sep_m: float | None
    dgps_age_s: float | None
    dgps_station: str | None


@dataclass(frozen=True, kw_only=True)
class RMC(Sentence):
    """Recommended minimum data. ``status`` 'A' valid or 'V' void; ``mode`` the NMEA 2.3
    mode letter (A autonomous, D differential, E estimated, F float RTK, M manual,
    N not valid, R RTK, S simulator) or None before NMEA 2.3."""

    kind = "RMC"
    time: dt.time | None
    status: str | None
    lat_deg: float | None
    lon_deg: float | None
    speed_mps: float | None
    course_deg: float | None
    date: dt.date | None
    mag_var_deg: float | None  # magnetic variation, east positive
    mode: str | None
    nav_status: str | None


@dataclass(frozen=True, kw_only=True)
class GSA(Sentence):
    """DOP and active satellites. ``fix_type`` 1 none, 2 2-D, 3 3-D."""

    kind = "GSA"
    selection: str | None
    fix_type: int | None
    prns: tuple[int, ...]
    pdop: float | None
    hdop: float | None
    vdop: float | None
    system_id: int | None


@dataclass(frozen=True)
class SatelliteInView:
    prn: int
    elevation_deg: float | None
    azimuth_deg: float | None
    snr_dbhz: float | None


@dataclass(frozen=True, kw_only=True)
class GSV(Sentence):
    """Satellites in view, one message of a numbered group."""

    kind = "GSV"
    total_messages: int
    message_number: int
    satellites_in_view: int | None
    satellites: tuple[SatelliteInView, ...]
    signal_id: str | None


@dataclass(frozen=True, kw_only=True)
class VTG(Sentence):
    """Course and speed over ground."""

    kind = "VTG"
    course_deg: float | None
    course_mag_deg: float | None
    speed_mps: float | None
    mode: str | None


@dataclass(frozen=True, kw_only=True)
class GST(Sentence):
    """Pseudorange error statistics, one sigma, metres; orientation of the error
    ellipse's semi-major axis in degrees from true north."""

    kind = "GST"
    time: dt.time | None
    rms_m: float | None
    semi_major_m: float | None
    semi_minor_m: float | None
    orientation_deg: float | None
    sigma_lat_m: float | None
    sigma_lon_m: float | None
    sigma_alt_m: float | None


@dataclass(frozen=True, kw_only=True)
class HDT(Sentence):
    """True heading, degrees clockwise from true north."""

    kind = "HDT"
    heading_deg: float | None


@dataclass(frozen=True, kw_only=True)
class ZDA(Sentence):
    """UTC time and date; local zone offset in hours and minutes."""

    kind = "ZDA"
    time: dt.time | None
    date: dt.date | None
    zone_hours: int | None
    zone_minutes: int | None


@dataclass(frozen=True, kw_only=True)
class Unparsed(Sentence):
    """A checksummed sentence of a type this module does not decode (proprietary
    ``$P...`` sentences among them); ``kind`` is kept per instance."""

    kind: str
    fields: tuple[str, ...]


# -- field readers ---------------------------------------------------------------------


_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)")
"""A decimal number as NMEA writes it: no exponent, no 'nan', no underscores."""


def _opt_float(text: str, name: str | None = None) -> float | None:
    """A number (finite: a run of hundreds of digits reads as infinity and is refused)."""
    if text == "":
        return None
    if not _NUMBER.fullmatch(text):
        raise MalformedSentence(f"{name or 'field'}: not a number: {text[:20]!r}", name)
    value = float(text)
    if not math.isfinite(value):
        raise OutOfRange(f"{name or 'field'}: not finite: {text[:20]!r}", name)
    return value


def _float(text: str, name: str, lo: float, hi: float) -> float | None:
    """A number within [lo, hi], else ``OutOfRange``."""
    value = _opt_float(text, name)
    if value is not None and not lo <= value <= hi:
        raise OutOfRange(f"{name} out of range [{lo:g}, {hi:g}]: {text[:20]!r}", name)
    return value


def _int(text: str, name: str, lo: int, hi: int) -> int | None:
    """An integer within [lo, hi]; '08' and '8.0' (some receivers) are accepted, '8.5' is not."""
    value = _float(text, name, lo, hi)
    if value is None:
        return None
    if not value.is_integer():
        raise MalformedSentence(f"{name}: not an integer: {text[:20]!r}", name)
    return int(value)


def _dop(text: str, name: str) -> float | None:
    """A dilution of precision in (0, 99.99]; 0 is a receiver's "not computed": None."""
    value = _float(text, name, 0.0, MAX_DOP)
    return None if value == 0.0 else value


def _direction(text: str, name: str) -> float | None:
    """A course or heading in [0, 360] degrees; 360 is read as 0."""
    value = _float(text, name, 0.0, 360.0)
    return 0.0 if value == 360.0 else value


def _sigma(text: str, name: str) -> float | None:
    return _float(text, name, 0.0, SIGMA_MAX_M)


def _opt_str(text: str) -> str | None:
    return text or None


def _angle(value: str, hemisphere: str, degree_digits: int, name: str) -> float | None:
    """(d)ddmm.mmmm plus a hemisphere letter to signed degrees."""
    if value == "" and hemisphere == "":
        return None
    if value == "" or hemisphere == "":
        raise MalformedSentence(f"{name}: coordinate without its hemisphere", name)
    dot = value.find(".")
    whole = value if dot < 0 else value[:dot]
    if len(whole) < 3 or not whole.isdigit():
        raise MalformedSentence(f"{name}: bad coordinate {value[:20]!r}", name)
    if len(whole) - 2 > degree_digits:  # ddmm / dddmm: more degree digits is no coordinate
        raise OutOfRange(f"{name}: more than {degree_digits} degree digits in {value[:20]!r}", name)
    degrees = int(whole[:-2])
    minutes = _opt_float(value[len(whole) - 2 :], name)
    if minutes is None or minutes >= 60.0:
        raise OutOfRange(f"{name}: minutes of 60 or more in {value[:20]!r}", name)
    result = degrees + minutes / 60.0
    limit = 90.0 if degree_digits == 2 else 180.0
    if not result <= limit:
        raise OutOfRange(f"{name}: coordinate out of range: {value[:20]!r}", name)
    if hemisphere in ("S", "W"):
        return -result
    if hemisphere in ("N", "E"):
        return result
    raise MalformedSentence(f"{name}: bad hemisphere {hemisphere[:4]!r}", name)


def _time(text: str) -> dt.time | None:
    """hhmmss[.sss] to a time of day (UTC)."""
    if text == "":
        return None
    whole, _, frac = text.partition(".")
    if len(whole) != 6 or not whole.isdigit() or (frac and not frac.isdigit()):
        raise MalformedSentence(f"bad time {text[:20]!r}", "time")
    h, m, s = int(whole[:2]), int(whole[2:4]), int(whole[4:])
    if h > 23 or m > 59 or s > 60:
        raise OutOfRange(f"bad time {text[:20]!r}", "time")
    micro = int(round(float("0." + frac[:9]) * 1e6)) if frac else 0
    micro = min(micro, 999_999)
    return dt.time(h, m, min(s, 59), micro)


def _ddmmyy(text: str) -> dt.date | None:
    """RMC date ddmmyy; two-digit years 80-99 are 19xx, 00-79 are 20xx."""
    if text == "":
        return None
    if len(text) != 6 or not text.isdigit():
        raise MalformedSentence(f"bad date {text[:20]!r}", "date")
    day, month, yy = int(text[:2]), int(text[2:4]), int(text[4:])
    year = 1900 + yy if yy >= 80 else 2000 + yy
    try:
        return dt.date(year, month, day)
    except ValueError:
        raise OutOfRange(f"bad date {text!r}", "date") from None


def _padded(fields: tuple[str, ...], n: int) -> list[str]:
    """Fields padded with empty strings to ``n`` (older NMEA versions send fewer)."""
    return list(fields) + [""] * (n - len(fields))


def _signed_variation(value: str, direction: str) -> float | None:
    """Magnetic variation, east positive; 999 and more (a receiver's "unknown") is None."""
    mag = _opt_float(value, "mag_var_deg")
    if mag is None or mag >= MAG_VAR_PLACEHOLDER_DEG:
        return None
    if not 0.0 <= mag <= MAG_VAR_MAX_DEG:
        raise OutOfRange(f"mag_var_deg out of range: {value[:20]!r}", "mag_var_deg")
    return -mag if direction == "W" else mag


def _speed(text: str, unit_mps: float, name: str) -> float | None:
    """A speed in the unit of ``unit_mps`` (m/s per unit) to m/s, within 0..150 m/s."""
    value = _opt_float(text, name)
    if value is None:
        return None
    mps = value * unit_mps
    if not 0.0 <= mps <= SPEED_MAX_MPS:
        raise OutOfRange(f"{name} out of range [0, {SPEED_MAX_MPS:g}] m/s: {text[:20]!r}", name)
    return mps


# -- sentence parsers ------------------------------------------------------------------


def _position(f: list[str], at: int, valid: bool) -> tuple[float | None, float | None]:
    """Latitude and longitude from four fields starting at ``at``: both or neither.
    Receivers without a fix send placeholders such as 36000.0000, or half a position;
    those are dropped, not fatal, when the sentence itself says the fix is invalid."""
    try:
        lat, lon = _angle(f[at], f[at + 1], 2, "lat_deg"), _angle(f[at + 2], f[at + 3], 3, "lon_deg")
        if (lat is None) != (lon is None):
            raise HalfPosition("latitude without longitude" if lon is None else "longitude without latitude",
                               "position")
    except MalformedSentence:
        if valid:
            raise
        return None, None
    return lat, lon


def _gga(fr: Frame, common: dict) -> GGA:
    f = _padded(fr.fields, 14)
    quality = _int(f[5], "quality", 0, MAX_QUALITY) or 0
    lat, lon = _position(f, 1, valid=quality > 0)
    return GGA(
        **common,
        time=_time(f[0]),
        lat_deg=lat,
        lon_deg=lon,
        quality=quality,
        satellites=_int(f[6], "satellites", 0, MAX_SATELLITES),
        hdop=_dop(f[7], "hdop"),
        alt_msl_m=_float(f[8], "alt_msl_m", *ALT_RANGE_M),
        geoid_sep_m=_float(f[10], "geoid_sep_m", -GEOID_SEP_MAX_M, GEOID_SEP_MAX_M),
        dgps_age_s=_float(f[12], "dgps_age_s", 0.0, DGPS_AGE_MAX_S),
        dgps_station=_opt_str(f[13]),
    )


def _rmc(fr: Frame, common: dict) -> RMC:
    f = _padded(fr.fields, 13)
    lat, lon = _position(f, 2, valid=f[1] == "A")
    return RMC(
        **common,
        time=_time(f[0]),
        status=_opt_str(f[1]),
        lat_deg=lat,
        lon_deg=lon,
        speed_mps=_speed(f[6], KNOT_MPS, "speed_mps"),
        course_deg=_direction(f[7], "course_deg"),
        date=_ddmmyy(f[8]),
        mag_var_deg=_signed_variation(f[9], f[10]),
        mode=_opt_str(f[11]),
        nav_status=_opt_str(f[12]),
    )


def _gsa(fr: Frame, common: dict) -> GSA:
    f = _padded(fr.fields, 18)
    prns = tuple(p for p in (_int(x, "prns", 1, 999) for x in f[2:14]) if p is not None)
    return GSA(
        **common,
        selection=_opt_str(f[0]),
        fix_type=_int(f[1], "fix_type", 1, 3),
        prns=prns,
        pdop=_dop(f[14], "pdop"),
        hdop=_dop(f[15], "hdop"),
        vdop=_dop(f[16], "vdop"),
        system_id=_int(f[17], "system_id", 0, 15) if len(fr.fields) > 17 else None,
    )


def _gsv(fr: Frame, common: dict) -> GSV:
    f = list(fr.fields)
    if len(f) < 3:
        raise MalformedSentence("GSV needs at least three fields")
    blocks = f[3:]
    signal_id = None
    if len(blocks) % 4 == 1:  # NMEA 4.1 appends a signal id
        signal_id = _opt_str(blocks.pop())
    if len(blocks) % 4:
        raise MalformedSentence("GSV satellite blocks are incomplete")
    sats = tuple(
        SatelliteInView(
            prn=_int(blocks[i], "prn", 1, 999) or 0,
            elevation_deg=_float(blocks[i + 1], "elevation_deg", -90.0, 90.0),
            azimuth_deg=_float(blocks[i + 2], "azimuth_deg", 0.0, 360.0),
            snr_dbhz=_float(blocks[i + 3], "snr_dbhz", 0.0, 99.0),
        )
        for i in range(0, len(blocks), 4)
        if blocks[i] != ""
    )
    total, number = _int(f[0], "total_messages", 1, 9), _int(f[1], "message_number", 1, 9)
    if total is None or number is None:
        raise MalformedSentence("GSV without message numbers", "message_number")
    if number > total:
        raise OutOfRange(f"GSV message {number} of {total}", "message_number")
    return GSV(
        **common,
        total_messages=total,
        message_number=number,
        satellites_in_view=_int(f[2], "satellites_in_view", 0, MAX_SATELLITES),
        satellites=sats,
        signal_id=signal_id,
    )


def _vtg(fr: Frame, common: dict) -> VTG:
    f = _padded(fr.fields, 9)
    if f[1] in ("T", "") and f[3] in ("M", "") and f[5] in ("N", ""):
        course, course_mag, knots, kmh, mode = f[0], f[2], f[4], f[6], f[8]
    else:  # NMEA 1.x: course true, course magnetic, knots, km/h without unit letters
        course, course_mag, knots, kmh, mode = f[0], f[1], f[2], f[3], ""
    speed_knots, speed_kmh = _speed(knots, KNOT_MPS, "speed_mps"), _speed(kmh, KMH_MPS, "speed_kmh")
    return VTG(
        **common,
        course_deg=_direction(course, "course_deg"),
        course_mag_deg=_direction(course_mag, "course_mag_deg"),
        speed_mps=speed_knots if speed_knots is not None else speed_kmh,
        mode=_opt_str(mode),
    )


def _gst(fr: Frame, common: dict) -> GST:
    f = _padded(fr.fields, 8)
    return GST(
        **common,
        time=_time(f[0]),
        rms_m=_sigma(f[1], "rms_m"),
        semi_major_m=_sigma(f[2], "semi_major_m"),
        semi_minor_m=_sigma(f[3], "semi_minor_m"),
        orientation_deg=_float(f[4], "orientation_deg", -360.0, 360.0),
        sigma_lat_m=_sigma(f[5], "sigma_lat_m"),
        sigma_lon_m=_sigma(f[6], "sigma_lon_m"),
        sigma_alt_m=_sigma(f[7], "sigma_alt_m"),
    )


def _hdt(fr: Frame, common: dict) -> HDT:
    f = _padded(fr.fields, 2)
    return HDT(**common, heading_deg=_direction(f[0], "heading_deg"))


def _zda(fr: Frame, common: dict) -> ZDA:
    f = _padded(fr.fields, 6)
    day, month, year = _int(f[1], "day", 1, 31), _int(f[2], "month", 1, 12), _int(f[3], "year", 1, 9999)
    date = None
    if day is not None and month is not None and year is not None:
        try:
            date = dt.date(year, month, day)
        except ValueError:
            raise OutOfRange(f"bad ZDA date {f[1:4]}", "date") from None
    return ZDA(
        **common,
        time=_time(f[0]),
        date=date,
        zone_hours=_int(f[4], "zone_hours", -13, 13),
        zone_minutes=_int(f[5], "zone_minutes", 0, 59),
    )


_PARSERS = {
    "GGA": _gga,
    "RMC": _rmc,
    "GSA": _gsa,
    "GSV": _gsv,
    "VTG": _vtg,
    "GST": _gst,
    "HDT": _hdt,
    "ZDA": _zda,
}

PARSED_TYPES = frozenset(_PARSERS)


def parse_frame(frame: Frame) -> Sentence:
    """Decode a framed sentence; unknown and proprietary types come back ``Unparsed``."""
    common = {"talker": frame.talker, "t_mono": frame.t_mono, "raw": frame.raw}
    parser = _PARSERS.get(frame.kind) if frame.talker != "P" else None
    if parser is None:
        return Unparsed(**common, kind=frame.kind, fields=frame.fields)
    return parser(frame, common)
