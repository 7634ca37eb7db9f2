"""Does an epoch fit its serial line? Bytes per epoch at worst-case field widths against the
line's bytes per second.

On an 8N1 UART each byte is 10 bits, so a line of ``baud`` carries ``baud / 10`` bytes per second
and an epoch at ``rate_hz`` may take at most ``baud / 10 / rate_hz`` bytes. The check uses the
longest each sentence can be (:func:`worst_case_bytes`), not one sample's length, so no position,
speed or sigma later in the run can overflow a line that passed at start. ``edge run`` refuses a
configuration whose set does not fit (:func:`check_config`, from the configuration's checks)
and names the largest set that does, chosen in :data:`PRIORITY`; it never trims in silence.
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Sequence
from dataclasses import dataclass

from ..nmea.checksum import MAX_SENTENCE_LEN
from ..nmea.encode import SENTENCE_ORDER, encode_sentence, validate_sentence_set
from ..nmea.fix import GpsFix

BITS_PER_BYTE = 10  # 8N1: start bit, 8 data bits, stop bit
ARDUPILOT_WINDOW_S = 0.150

PRIORITY = ("GGA", "RMC", "HDT", "VTG", "GSA", "GST")
"""What a line that cannot carry everything keeps first: GGA and RMC (the fix: ArduPilot, gpsd
and ROS need both), HDT (ArduPilot's GPS yaw, which it drops when the last HDT is 300 ms old),
VTG (decoded by ArduPilot, redundant with RMC), then GSA and GST (ignored by ArduPilot)."""

_WIDEST = GpsFix(
    utc=dt.datetime(2026, 12, 31, 23, 59, 59, 990000, tzinfo=dt.timezone.utc),
    lat_deg=-89.98765432, lon_deg=-179.98765432, alt_msl_m=-999.99, geoid_sep_m=-107.0, quality=1,
    satellites=99, hdop=99.99, pdop=99.99, vdop=99.99, fix_type=3, speed_mps=99.0, course_deg=359.99,
    heading_deg=359.99, mag_var_deg=29.9, rms_m=999.99, semi_major_m=999.99, semi_minor_m=999.99,
    orientation_deg=179.9, sigma_lat_m=999.99, sigma_lon_m=999.99, sigma_alt_m=999.99,
)
"""Every field at its widest: negative coordinates and altitude, a three-digit negative geoid
separation, two-digit satellites, DOPs of 99.99, 99 m/s (192 knots), a magnetic course of three
digits, sigmas of 999.99 m."""


def wire_time_s(nbytes: int, baud: int) -> float:
    """Seconds that ``nbytes`` take on an 8N1 serial line at ``baud``."""
    return nbytes * BITS_PER_BYTE / baud


def line_bytes_per_s(baud: int) -> float:
    """Bytes per second an 8N1 line at ``baud`` carries."""
    return baud / BITS_PER_BYTE


def worst_case_bytes(kind: str) -> int:
    """The longest ``kind`` sentence the encoder writes, CR LF included: GGA and RMC the 82-byte
    limit (their coordinates lose decimals only to stay within it), the others encoded with every
    field at its widest."""
    if kind in ("GGA", "RMC"):
        return MAX_SENTENCE_LEN
    return min(len(encode_sentence(kind, _WIDEST)), MAX_SENTENCE_LEN)


def epoch_bytes(sentences: Sequence[str]) -> int:
    """Worst-case bytes of one epoch of ``sentences``."""
    return sum(worst_case_bytes(k) for k in validate_sentence_set(sentences))


def fix_window_s(epoch: Sequence[bytes], baud: int) -> float:
    """On a serial line at ``baud``, seconds from the end of the first to the end of the last of
    the epoch's GGA, RMC and VTG: what ArduPilot requires within 150 ms."""
    ends, elapsed = [], 0
    for sentence in epoch:
        elapsed += len(sentence)
        if sentence[3:6] in (b"GGA", b"RMC", b"VTG"):
            ends.append(elapsed)
    if len(ends) < 2:
        return 0.0
    return wire_time_s(ends[-1] - ends[0], baud)


@dataclass(frozen=True)
class LineBudget:
    """How an epoch fits on a serial line: its bytes, its wire time against the period (s), and
    the GGA-to-VTG window (s)."""

    baud: int
    epoch_bytes: int
    epoch_s: float
    period_s: float
    fix_window_s: float

    @property
    def fits(self) -> bool:
        return self.epoch_s <= self.period_s

    @property
    def ardupilot_ok(self) -> bool:
        return self.fix_window_s <= ARDUPILOT_WINDOW_S


def line_budget(epoch: Sequence[bytes], baud: int, rate_hz: float) -> LineBudget:
    """The budget of one encoded epoch (a list of sentences)."""
    nbytes = sum(len(s) for s in epoch)
    return LineBudget(baud, nbytes, wire_time_s(nbytes, baud), 1.0 / rate_hz, fix_window_s(epoch, baud))


def worst_case_budget(sentences: Sequence[str], baud: int, rate_hz: float) -> LineBudget:
    """The budget of ``sentences`` at worst-case widths."""
    kinds = validate_sentence_set(sentences)
    return line_budget([b"$GP" + k.encode() + b"," * (worst_case_bytes(k) - 6) for k in kinds], baud, rate_hz)


def fitting_set(sentences: Sequence[str], baud: int, rate_hz: float) -> tuple[str, ...]:
    """The largest part of ``sentences`` that fits the line: the wanted kinds taken in
    :data:`PRIORITY` up to the first that no longer fits, in ``SENTENCE_ORDER``; empty where not
    even the first fits."""
    wanted = validate_sentence_set(sentences)
    room = line_bytes_per_s(baud) / rate_hz
    kept, used = set(), 0
    for kind in (k for k in PRIORITY if k in wanted):
        used += worst_case_bytes(kind)
        if used > room:
            break
        kept.add(kind)
    return tuple(k for k in SENTENCE_ORDER if k in kept)


def check_config(sentences: Sequence[str], baud: int, rate_hz: float) -> str | None:
    """Why ``sentences`` at ``rate_hz`` do not fit a serial line at ``baud`` (one line naming what
    would), or None where they do."""
    b = worst_case_budget(sentences, baud, rate_hz)
    if b.fits:
        return None
    kinds = validate_sentence_set(sentences)
    need = b.epoch_bytes * rate_hz
    keep = fitting_set(kinds, baud, rate_hz)
    hint = f"send at most {', '.join(keep)} (output.sentences), " if keep else ""
    return (f"{', '.join(kinds)} at {rate_hz:g} Hz need up to {need:.0f} B/s ({b.epoch_bytes} B an epoch), "
            f"the line carries {line_bytes_per_s(baud):.0f} B/s at {baud} baud: {hint}"
            "lower output.rate_hz or raise the baud")


def ardupilot_warning(sentences: Sequence[str], baud: int) -> str | None:
    """A warning where GGA, RMC and VTG of a worst-case epoch span more than ArduPilot's 150 ms."""
    b = worst_case_budget(sentences, baud, 1.0)
    if b.ardupilot_ok:
        return None
    return (f"at {baud} baud GGA, RMC and VTG span up to {b.fix_window_s * 1000:.0f} ms; ArduPilot needs them "
            "within 150 ms (use 9600 baud or more)")
