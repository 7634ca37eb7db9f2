"""Emit fixes as a GPS receiver does: one burst of sentences per epoch, at 1-10 Hz.

Each epoch is encoded once and handed to every sink in a single write, so the
sentences of one epoch leave back to back. On a real serial line the bytes still take
time: at 8N1 each byte is 10 bits, so an epoch of 300 bytes needs 625 ms at 4800 baud.
``line_budget`` checks before the first epoch that an epoch fits in the period and that
GGA, RMC and VTG complete within ArduPilot's 150 ms window.
"""

from __future__ import annotations

import datetime as dt
import logging
import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

from ..nmea.encode import DEFAULT_SENTENCES, encode_epoch, validate_sentence_set
from ..nmea.fix import GpsFix
from .sinks import Sink

log = logging.getLogger(__name__)

ARDUPILOT_WINDOW_S = 0.150
_UNIX_EPOCH = dt.datetime(1970, 1, 1, tzinfo=dt.timezone.utc)
RATE_RANGE_HZ = (1.0, 10.0)
BITS_PER_BYTE = 10  # 8N1: start bit, 8 data bits, stop bit


def wire_time_s(nbytes: int, baud: int) -> float:
    """Seconds that ``nbytes`` take on an 8N1 serial line at ``baud``."""
    return nbytes * BITS_PER_BYTE / baud


def fix_window_s(epoch: Sequence[bytes], baud: int) -> float:
    """On a serial line at ``baud``, seconds from the end of the first to the end of the
    last of the epoch's GGA, RMC and VTG: what ArduPilot requires within 150 ms."""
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
    """How an epoch fits on a serial line."""

    baud: int
    epoch_bytes: int
    epoch_s: float
    period_s: float
    fix_window_s: float

    @property
    def fits(self) -> bool:
        return self.epoch_s < self.period_s

    @property
    def ardupilot_ok(self) -> bool:
        return self.fix_window_s <= ARDUPILOT_WINDOW_S


def line_budget(epoch: Sequence[bytes], baud: int, rate_hz: float) -> LineBudget:
    nbytes = sum(len(s) for s in epoch)
    return LineBudget(baud, nbytes, wire_time_s(nbytes, baud), 1.0 / rate_hz, fix_window_s(epoch, baud))


@dataclass
class EmitterStats:
    epochs: int = 0
    bytes: int = 0
    late_epochs: int = 0
    encode_errors: int = 0
    last_error: str | None = None
    sink_failures: dict = field(default_factory=dict)


class NmeaEmitter:
    """Encode fixes and send each epoch to every sink.

    ``sentences`` is the configured set (any of GGA, RMC, VTG, GSA, GST, HDT), always
    sent in the order GGA, RMC, VTG, GSA, GST, HDT; ``talker`` is 'GP' or 'GN'.
    """

    def __init__(
        self,
        sinks: Sequence[Sink],
        sentences=DEFAULT_SENTENCES,
        talker: str = "GN",
        rate_hz: float = 1.0,
    ):
        lo, hi = RATE_RANGE_HZ
        if not lo <= rate_hz <= hi:
            raise ValueError(f"rate must be between {lo:g} and {hi:g} Hz, not {rate_hz:g}")
        if talker not in ("GP", "GN"):
            raise ValueError("talker must be GP or GN")
        self.sinks = list(sinks)
        self.sentences = validate_sentence_set(sentences)
        self.talker = talker
        self.rate_hz = rate_hz
        self.stats = EmitterStats()
        self._last_utc: dt.datetime | None = None

    def encode(self, fix: GpsFix) -> list[bytes]:
        return encode_epoch(fix, self.sentences, self.talker)

    def emit(self, fix: GpsFix) -> bytes:
        """Send one epoch; returns the bytes sent (empty if the fix could not be encoded)."""
        try:
            epoch = b"".join(self.encode(fix))
        except (ValueError, OverflowError) as exc:
            self.stats.encode_errors += 1
            self.stats.last_error = str(exc)
            log.error("cannot encode fix: %s", exc)
            return b""
        for sink in self.sinks:
            if not sink.write(epoch):
                key = sink.describe()
                self.stats.sink_failures[key] = self.stats.sink_failures.get(key, 0) + 1
        self.stats.epochs += 1
        self.stats.bytes += len(epoch)
        return epoch

    def next_utc(self, wall_s: float, resolution_s: float | None = None) -> dt.datetime:
        """UTC time to stamp an epoch sent at wall-clock ``wall_s``: floored to
        ``resolution_s`` (default the 1/rate grid) and strictly increasing, by the
        0.01 s that NMEA can show when two epochs fall into one step."""
        step = 1.0 / self.rate_hz if resolution_s is None else resolution_s
        centis = round(math.floor(wall_s / step + 1e-9) * step * 100)  # NMEA shows 0.01 s
        utc = _UNIX_EPOCH + dt.timedelta(seconds=centis // 100, milliseconds=10 * (centis % 100))
        if self._last_utc is not None and utc <= self._last_utc:
            utc = self._last_utc + dt.timedelta(seconds=0.01)
        self._last_utc = utc
        return utc

    def run(
        self,
        fix_at: Callable[[dt.datetime], GpsFix],
        stop: threading.Event,
        duration_s: float | None = None,
        on_epoch: Callable[[GpsFix, bytes], None] | None = None,
    ) -> None:
        """Emit ``fix_at(utc)`` every 1/rate seconds until ``stop`` is set.

        Epochs sit on a fixed monotonic schedule, started 5 ms after a step of the
        wall clock's 1/rate grid so that each epoch's time is that step; if the process
        falls more than a period behind, missed epochs are skipped (and counted), never
        sent in a burst.
        """
        period = 1.0 / self.rate_hz
        start = time.monotonic() + (period - time.time() % period) + 0.005
        k = 0
        while not stop.is_set():
            due = start + k * period
            if duration_s is not None and due - start >= duration_s:
                break
            now = time.monotonic()
            if now < due:
                if stop.wait(due - now):
                    break
            elif now - due > period:
                missed = int((now - due) / period)
                self.stats.late_epochs += missed
                k += missed
                continue
            fix = fix_at(self.next_utc(time.time()))
            sent = self.emit(fix)
            if on_epoch is not None:
                on_epoch(fix, sent)
            k += 1

    def close(self) -> None:
        for sink in self.sinks:
            sink.close()


def replay_fixes(
    emitter: NmeaEmitter,
    fixes: Sequence[GpsFix],
    stop: threading.Event,
    speed: float = 1.0,
    restamp: bool = True,
    on_epoch: Callable[[GpsFix, bytes], None] | None = None,
) -> int:
    """Send recorded fixes with their recorded spacing (divided by ``speed``).

    With ``restamp`` each fix leaves with the current UTC time, so that consumers which
    check time (gpsd, autopilots) accept it; otherwise with its recorded time. Fixes
    without a UTC time are skipped unless restamped. Returns the number sent.
    """
    if speed <= 0:
        raise ValueError("speed must be positive")
    timed = [f for f in fixes if f.utc is not None or restamp]
    if not timed:
        return 0
    start = time.monotonic()
    origin = timed[0].utc
    last_offset = 0.0
    sent = 0
    for fix in timed:
        if fix.utc is not None and origin is not None:
            offset = (fix.utc - origin).total_seconds() / speed
        else:
            offset = last_offset + 1.0 / speed
        offset = max(offset, last_offset)
        last_offset = offset
        delay = start + offset - time.monotonic()
        if delay > 0 and stop.wait(delay):
            break
        if stop.is_set():
            break
        if restamp:
            fix = replace(fix, utc=emitter.next_utc(time.time(), resolution_s=0.01))
        data = emitter.emit(fix)
        sent += bool(data)
        if on_epoch is not None:
            on_epoch(fix, data)
    return sent
