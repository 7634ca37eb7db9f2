"""Emit fixes as a GPS receiver does: one burst of sentences per epoch, at 1-10 Hz.

Each epoch is encoded once and handed to every sink in a single write, so the
sentences of one epoch leave back to back. On a real serial line the bytes still take
time: at 8N1 each byte is 10 bits, so an epoch of 300 bytes needs 625 ms at 4800 baud.
``line_budget`` checks before the first epoch that an epoch fits in the period and that
GGA, RMC and VTG complete within ArduPilot's 150 ms window (:mod:`.budget`, which holds the
line arithmetic; its names are re-exported here).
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
from .budget import ARDUPILOT_WINDOW_S, BITS_PER_BYTE, LineBudget, fix_window_s, line_budget, wire_time_s
from .sinks import Sink

__all__ = ["ARDUPILOT_WINDOW_S", "BITS_PER_BYTE", "EmitterStats", "LineBudget", "NmeaEmitter", "fix_window_s",
           "line_budget", "replay_fixes", "wire_time_s"]

log = logging.getLogger(__name__)

_UNIX_EPOCH = dt.datetime(1970, 1, 1, tzinfo=dt.timezone.utc)
RATE_RANGE_HZ = (1.0, 10.0)


@dataclass
class EmitterStats:
    """Epochs sent, and every loss by where and why: ``sink_failures`` (writes a sink refused, by
    sink), ``sink_drops`` (each sink's lost epochs by reason), ``late_epochs`` (skipped, never
    burst), ``encode_errors``; ``time``: where the epochs' UTC came from (the owner's clock report);
    ``publisher``: the counters of what drives the emitter (the loop's track resets, altitude)."""

    epochs: int = 0
    bytes: int = 0
    late_epochs: int = 0
    encode_errors: int = 0
    last_error: str | None = None
    sink_failures: dict = field(default_factory=dict)
    sink_drops: dict = field(default_factory=dict)
    time: dict = field(default_factory=dict)
    publisher: dict = field(default_factory=dict)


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
            if sink.drops:
                self.stats.sink_drops[sink.describe()] = dict(sink.drops)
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

    def reset_time(self) -> None:
        """Forget the last UTC sent: the time base changed (the receiver's time replaced the
        host's), so the next epoch may lie before it."""
        self._last_utc = None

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
            if sink.drops:                        # what a sink's own thread lost after the last epoch
                self.stats.sink_drops[sink.describe()] = dict(sink.drops)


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
