"""Typed NMEA 0183 sentences with named fields in SI units.

Units: degrees (latitude north positive, longitude east positive, courses and headings
clockwise from true north unless the field name says magnetic), metres, metres per
second, seconds. An empty field is None. ``parse_frame`` turns a checksummed
``Frame`` into one of these records or raises ``MalformedSentence``.
"""

from __future__ import annotations

import datetime as dt
import re
from dataclasses import dataclass

from .framing import Frame

KNOT_MPS = 1852.0 / 3600.0
KMH_MPS = 1000.0 / 3600.0


class MalformedSentence(ValueError):
    """A sentence with a valid checksum whose fields cannot be read."""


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


def _opt_float(text: str) -> float | None:
    if text == "":
        return None
    if not _NUMBER.fullmatch(text):
        raise MalformedSentence(f"not a number: {text!r}")
    return float(text)


def _opt_int(text: str) -> int | None:
    """An integer field; '08' and '8.0' (some receivers) are accepted, '8.5' is not."""
    if text == "":
        return None
    if not _NUMBER.fullmatch(text):
        raise MalformedSentence(f"not an integer: {text!r}")
    value = float(text)
    if not value.is_integer():
        raise MalformedSentence(f"not an integer: {text!r}")
    return int(value)


def _opt_str(text: str) -> str | None:
    return text or None


def _angle(value: str, hemisphere: str, degree_digits: int) -> float | None:
    """(d)ddmm.mmmm plus a hemisphere letter to signed degrees."""
    if value == "" and hemisphere == "":
        return None
    if value == "" or hemisphere == "":
        raise MalformedSentence("coordinate without its hemisphere")
    dot = value.find(".")
    whole = value if dot < 0 else value[:dot]
    if len(whole) < 3 or not whole.isdigit():
        raise MalformedSentence(f"bad coordinate {value!r}")
    degrees = int(whole[:-2])
    minutes = _opt_float(value[len(whole) - 2 :])
    if minutes is None or minutes >= 60.0:
        raise MalformedSentence(f"bad minutes in {value!r}")
    result = degrees + minutes / 60.0
    limit = 90.0 if degree_digits == 2 else 180.0
    if result > limit:
        raise MalformedSentence(f"coordinate out of range: {value!r}")
    if hemisphere in ("S", "W"):
        return -result
    if hemisphere in ("N", "E"):
        return result
    raise MalformedSentence(f"bad hemisphere {hemisphere!r}")


def _time(text: str) -> dt.time | None:
    """hhmmss[.sss] to a time of day (UTC)."""
    if text == "":
        return None
    whole, _, frac = text.partition(".")
    if len(whole) != 6 or not whole.isdigit() or (frac and not frac.isdigit()):
        raise MalformedSentence(f"bad time {text!r}")
    h, m, s = int(whole[:2]), int(whole[2:4]), int(whole[4:])
    if h > 23 or m > 59 or s > 60:
        raise MalformedSentence(f"bad time {text!r}")
    micro = int(round(float("0." + frac) * 1e6)) if frac else 0
    micro = min(micro, 999_999)
    return dt.time(h, m, min(s, 59), micro)


def _ddmmyy(text: str) -> dt.date | None:
    """RMC date ddmmyy; two-digit years 80-99 are 19xx, 00-79 are 20xx."""
    if text == "":
        return None
    if len(text) != 6 or not text.isdigit():
        raise MalformedSentence(f"bad date {text!r}")
    day, month, yy = int(text[:2]), int(text[2:4]), int(text[4:])
    year = 1900 + yy if yy >= 80 else 2000 + yy
    try:
        return dt.date(year, month, day)
    except ValueError:
        raise MalformedSentence(f"bad date {text!r}") from None


def _padded(fields: tuple[str, ...], n: int) -> list[str]:
    """Fields padded with empty strings to ``n`` (older NMEA versions send fewer)."""
    return list(fields) + [""] * (n - len(fields))


def _signed_variation(value: str, direction: str) -> float | None:
    mag = _opt_float(value)
    if mag is None:
        return None
    return -mag if direction == "W" else mag


# -- sentence parsers ------------------------------------------------------------------


def _position(f: list[str], at: int, valid: bool) -> tuple[float | None, float | None]:
    """Latitude and longitude from four fields starting at ``at``. Receivers without a
    fix send placeholders such as 36000.0000; those are dropped, not fatal, when the
    sentence itself says the fix is invalid."""
    try:
        return _angle(f[at], f[at + 1], 2), _angle(f[at + 2], f[at + 3], 3)
    except MalformedSentence:
        if valid:
            raise
        return None, None


def _gga(fr: Frame, common: dict) -> GGA:
    f = _padded(fr.fields, 14)
    quality = _opt_int(f[5]) or 0
    lat, lon = _position(f, 1, valid=quality > 0)
    return GGA(
        **common,
        time=_time(f[0]),
        lat_deg=lat,
        lon_deg=lon,
        quality=quality,
        satellites=_opt_int(f[6]),
        hdop=_opt_float(f[7]),
        alt_msl_m=_opt_float(f[8]),
        geoid_sep_m=_opt_float(f[10]),
        dgps_age_s=_opt_float(f[12]),
        dgps_station=_opt_str(f[13]),
    )


def _rmc(fr: Frame, common: dict) -> RMC:
    f = _padded(fr.fields, 13)
    knots = _opt_float(f[6])
    lat, lon = _position(f, 2, valid=f[1] == "A")
    return RMC(
        **common,
        time=_time(f[0]),
        status=_opt_str(f[1]),
        lat_deg=lat,
        lon_deg=lon,
        speed_mps=None if knots is None else knots * KNOT_MPS,
        course_deg=_opt_float(f[7]),
        date=_ddmmyy(f[8]),
        mag_var_deg=_signed_variation(f[9], f[10]),
        mode=_opt_str(f[11]),
        nav_status=_opt_str(f[12]),
    )


def _gsa(fr: Frame, common: dict) -> GSA:
    f = _padded(fr.fields, 18)
    prns = tuple(p for p in (_opt_int(x) for x in f[2:14]) if p is not None)
    return GSA(
        **common,
        selection=_opt_str(f[0]),
        fix_type=_opt_int(f[1]),
        prns=prns,
        pdop=_opt_float(f[14]),
        hdop=_opt_float(f[15]),
        vdop=_opt_float(f[16]),
        system_id=_opt_int(f[17]) if len(fr.fields) > 17 else None,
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
            prn=_opt_int(blocks[i]) or 0,
            elevation_deg=_opt_float(blocks[i + 1]),
            azimuth_deg=_opt_float(blocks[i + 2]),
            snr_dbhz=_opt_float(blocks[i + 3]),
        )
        for i in range(0, len(blocks), 4)
        if blocks[i] != ""
    )
    total, number = _opt_int(f[0]), _opt_int(f[1])
    if total is None or number is None:
        raise MalformedSentence("GSV without message numbers")
    return GSV(
        **common,
        total_messages=total,
        message_number=number,
        satellites_in_view=_opt_int(f[2]),
        satellites=sats,
        signal_id=signal_id,
    )


def _vtg(fr: Frame, common: dict) -> VTG:
    f = _padded(fr.fields, 9)
    if f[1] in ("T", "") and f[3] in ("M", "") and f[5] in ("N", ""):
        course, course_mag, knots, kmh, mode = f[0], f[2], f[4], f[6], f[8]
    else:  # NMEA 1.x: course true, course magnetic, knots, km/h without unit letters
        course, course_mag, knots, kmh, mode = f[0], f[1], f[2], f[3], ""
    speed_knots, speed_kmh = _opt_float(knots), _opt_float(kmh)
    if speed_knots is not None:
        speed = speed_knots * KNOT_MPS
    elif speed_kmh is not None:
        speed = speed_kmh * KMH_MPS
    else:
        speed = None
    return VTG(
        **common,
        course_deg=_opt_float(course),
        course_mag_deg=_opt_float(course_mag),
        speed_mps=speed,
        mode=_opt_str(mode),
    )


def _gst(fr: Frame, common: dict) -> GST:
    f = _padded(fr.fields, 8)
    return GST(
        **common,
        time=_time(f[0]),
        rms_m=_opt_float(f[1]),
        semi_major_m=_opt_float(f[2]),
        semi_minor_m=_opt_float(f[3]),
        orientation_deg=_opt_float(f[4]),
        sigma_lat_m=_opt_float(f[5]),
        sigma_lon_m=_opt_float(f[6]),
        sigma_alt_m=_opt_float(f[7]),
    )


def _hdt(fr: Frame, common: dict) -> HDT:
    f = _padded(fr.fields, 2)
    return HDT(**common, heading_deg=_opt_float(f[0]))


def _zda(fr: Frame, common: dict) -> ZDA:
    f = _padded(fr.fields, 6)
    day, month, year = _opt_int(f[1]), _opt_int(f[2]), _opt_int(f[3])
    date = None
    if day is not None and month is not None and year is not None:
        try:
            date = dt.date(year, month, day)
        except ValueError:
            raise MalformedSentence(f"bad ZDA date {f[1:4]}") from None
    return ZDA(
        **common,
        time=_time(f[0]),
        date=date,
        zone_hours=_opt_int(f[4]),
        zone_minutes=_opt_int(f[5]),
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

