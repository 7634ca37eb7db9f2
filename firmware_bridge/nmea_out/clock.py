"""The UTC that output epochs carry: the receiver's, not the host's.

A robot without network time or a real-time clock boots into a wrong date, so the host clock
cannot stamp NMEA. Each receiver epoch gives one sample of ``offset = receiver UTC - loop time``
(the epoch's UTC against its time of validity on the loop's clock, seconds); the offset is
smoothed over epochs (an exponential average, weight ``smoothing``), a sample more than
``jump_s`` from it is an outlier (counted, ignored) unless ``confirm`` outliers in a row agree
with one another: then the receiver's clock has jumped (a leap second, a receiver that found its
time) and the offset moves there (counted). Output time = loop time + offset.

Until the first receiver epoch with a date, the host clock stands in (``source`` "host"): the
caller logs a warning once and the status says so.
"""

from __future__ import annotations

import datetime as dt
import logging
from collections.abc import Callable

log = logging.getLogger(__name__)
_UNIX_EPOCH = dt.datetime(1970, 1, 1, tzinfo=dt.timezone.utc)


class NmeaClock:
    """Loop time (s) to UTC: the receiver's while it has given one, else ``host_s(t)`` (UNIX s)."""

    def __init__(self, host_s: Callable[[float], float], smoothing: float = 0.1, jump_s: float = 1.0,
                 confirm: int = 3):
        self.host_s = host_s
        self.smoothing, self.jump_s, self.confirm = smoothing, jump_s, confirm
        self.offset_s: float | None = None
        self.samples = 0
        self.outliers = 0
        self.jumps = 0
        self.host_epochs = 0            # output epochs stamped by the host clock
        self.generation = 0             # changes when the time base does (first sample, a jump)
        self._candidates: list[float] = []
        self._warned = False

    @property
    def source(self) -> str:
        return "host" if self.offset_s is None else "receiver"

    def observe(self, utc: dt.datetime | None, t: float) -> None:
        """One receiver epoch: its UTC (None: the receiver has no date yet) valid at loop time ``t``."""
        if utc is None:
            return
        if utc.tzinfo is None:
            utc = utc.replace(tzinfo=dt.timezone.utc)
        sample = (utc - _UNIX_EPOCH).total_seconds() - t
        self.samples += 1
        if self.offset_s is None:
            self._set(sample)
            return
        if abs(sample - self.offset_s) <= self.jump_s:
            self._candidates.clear()
            self.offset_s += self.smoothing * (sample - self.offset_s)
            return
        self.outliers += 1
        if self._candidates and abs(sample - self._candidates[-1]) > self.jump_s:
            self._candidates.clear()
        self._candidates.append(sample)
        if len(self._candidates) >= self.confirm:
            self.jumps += 1
            log.warning("the receiver's clock jumped by %.3f s", sample - self.offset_s)
            self._set(sum(self._candidates) / len(self._candidates))

    def _set(self, offset: float) -> None:
        self.offset_s = offset
        self._candidates.clear()
        self.generation += 1

    def unix_s(self, t: float) -> float:
        """UNIX seconds of loop time ``t`` (the host's where the receiver has given no time yet,
        counted and warned about once)."""
        if self.offset_s is not None:
            return t + self.offset_s
        self.host_epochs += 1
        if not self._warned:
            self._warned = True
            log.warning("no time from the GPS receiver yet: NMEA times come from the host clock")
        return self.host_s(t)

    def utc(self, t: float) -> dt.datetime:
        return dt.datetime.fromtimestamp(self.unix_s(t), dt.timezone.utc)

    def report(self) -> dict:
        return {"source": self.source, "offset_s": None if self.offset_s is None else round(self.offset_s, 3),
                "receiver_samples": self.samples, "host_epochs": self.host_epochs, "outliers": self.outliers,
                "jumps": self.jumps}
