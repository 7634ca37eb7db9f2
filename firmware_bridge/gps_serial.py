"""Read a GPS receiver on a serial port, as the robot runs it.

* Port and baud come from configuration; ``baud=None`` detects the rate by trying each
  of ``bauds`` until checksummed sentences arrive.
* A port that vanishes (USB unplugged, a pseudo-terminal whose other end closed) is
  reopened by path with exponential backoff, without restarting the process; the last
  good baud is tried first.
* Each sentence is stamped on arrival with the host's monotonic clock
  (``time.monotonic()``, seconds), the time at which the read that brought its last byte
  returned.
* Stale data is dropped, not delivered late (``max_age_s``, 1 s by default; counted in
  ``GpsSerialStats.stale_epochs`` and ``stale_sentences``). A fix or a GGA is stale when
  it is delivered more than ``max_age_s`` after its last sentence was read (the reader or
  its consumer fell behind), or when its first sentence was read more than ``max_age_s``
  later than its receiver time says it was sent: the bytes waited in the port's buffer
  while the reader was stalled, and were stamped fresh only when read (see
  ``LinkDelay``). Epochs without a time of day are judged by the first rule alone. (The
  age is not counted from an epoch's first sentence: at 4800 baud an epoch takes about
  a second to arrive.)
"""

from __future__ import annotations

import datetime as dt
import logging
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field

import serial

from .nmea.fix import GpsFix
from .nmea.reader import NmeaReader
from .nmea.sentences import GGA, Sentence

log = logging.getLogger(__name__)

DEFAULT_BAUDS = (4800, 9600, 38400, 115200, 19200, 57600, 230400)
"""Tried in this order: the NMEA standard rate (SiRF, the paper's BU-353-S4), the common
consumer rate (u-blox NEO-6M), then faster ones."""


@dataclass(frozen=True)
class GpsSerialConfig:
    """Serial GPS settings. Times in seconds."""

    port: str
    baud: int | None = None  # None: detect
    bauds: tuple[int, ...] = DEFAULT_BAUDS
    detect_window_s: float = 2.5  # listening time per candidate baud
    detect_sentences: int = 2  # checksummed sentences that confirm a baud
    read_timeout_s: float = 0.05
    epoch_idle_s: float | None = None  # None: derived from the baud
    initial_backoff_s: float = 0.05
    max_backoff_s: float = 1.0
    require_checksum: bool = True
    max_age_s: float | None = 1.0  # None: never drop stale fixes

    def idle_for(self, baud: int) -> float:
        """Silence after which an epoch counts as complete: two 82-byte sentences'
        worth of line time, at least 0.2 s."""
        if self.epoch_idle_s is not None:
            return self.epoch_idle_s
        return max(0.2, 2 * 82 * 10 / baud)


@dataclass
class GpsSerialStats:
    state: str = "closed"  # closed, opening, detecting, connected, disconnected
    baud: int | None = None
    connects: int = 0
    disconnects: int = 0
    bytes: int = 0
    last_error: str | None = None
    last_data_mono: float | None = None
    detect_attempts: dict = field(default_factory=dict)
    stale_epochs: int = 0  # fixes dropped as stale (see the module docstring)
    stale_sentences: int = 0  # GGA sentences dropped as stale
    max_stale_s: float = 0.0  # the oldest data dropped (s)


_DAY_S = 86400.0


def _seconds_of_day(t: dt.time) -> float:
    return t.hour * 3600 + t.minute * 60 + t.second + t.microsecond / 1e6


class LinkDelay:
    """How late a time-stamped sentence was read, against the freshest reads so far (s).

    ``offset = t_mono - receiver time of day`` is the link's delay plus a constant; its
    smallest value (the freshest read) is the baseline, allowed to creep up by
    ``drift_per_s`` (1 %: a host crystal against GPS time, or an emulator pacing itself with
    sleeps) so that a clock running slow never accumulates into lateness. When the
    receiver's time jumps (a restart, a new receiver) or runs slower still (a recording
    replayed at half speed), reads look late; once that has lasted ``rebase_after_s`` of
    host time the baseline is taken afresh (a stall's backlog arrives within a moment, a
    jump does not), so such a stream loses at most the epochs of that second each time.
    """

    def __init__(self, rebase_after_s: float = 1.0, drift_per_s: float = 0.01):
        self.rebase_after_s = rebase_after_s
        self.drift_per_s = drift_per_s
        self._base: float | None = None
        self._base_t: float = 0.0
        self._late_since: float | None = None

    def lateness(self, t_mono: float, tod: dt.time, late_s: float) -> float:
        """Seconds by which a sentence stamped ``t_mono`` with receiver time ``tod`` was read
        later than the freshest; ``late_s`` is what counts as late (for the rebase rule)."""
        offset = t_mono - _seconds_of_day(tod)
        if self._base is None:
            self._rebase(offset, t_mono)
            return 0.0
        base = self._base + self.drift_per_s * max(t_mono - self._base_t, 0.0)
        excess = (offset - base + _DAY_S / 2) % _DAY_S - _DAY_S / 2  # across midnight
        if excess < 0:
            self._rebase(offset, t_mono)
            return 0.0
        if excess <= late_s:
            self._late_since = None
            return excess
        if self._late_since is None:
            self._late_since = t_mono
        elif t_mono - self._late_since > self.rebase_after_s:
            self._rebase(offset, t_mono)
            return 0.0
        return excess

    def _rebase(self, offset: float, t_mono: float) -> None:
        self._base, self._base_t, self._late_since = offset, t_mono, None


def _read_available(port: serial.Serial) -> bytes:
    """What has arrived, or the first byte within the timeout. Never a large blocking
    read: pyserial drops the bytes a read had gathered when the device vanishes."""
    waiting = port.in_waiting
    return port.read(waiting if waiting else 1)


class SerialGpsReader:
    """Yields ``Sentence`` and ``GpsFix`` objects from a serial GPS, reconnecting forever.

    Use ``events(stop)`` from one thread; set ``stop`` (a ``threading.Event``) to end it.
    ``stats`` and ``reader.stats`` (counts of sentences, rejections) may be read from
    any thread.
    """

    def __init__(self, config: GpsSerialConfig, on_data=None):
        """``on_data(bytes, t_mono)``, if given, sees every chunk read (a recorder's tap)."""
        self.config = config
        self.on_data = on_data
        self.stats = GpsSerialStats()
        self.reader = NmeaReader(require_checksum=config.require_checksum)
        self._port: serial.Serial | None = None
        self._backoff = config.initial_backoff_s
        self._link = LinkDelay(rebase_after_s=config.max_age_s or 1.0)

    # -- public ----------------------------------------------------------------------

    def events(self, stop: threading.Event) -> Iterator[Sentence | GpsFix]:
        try:
            while not stop.is_set():
                if self._port is None:
                    yield from self._fresh(self._connect(stop))
                    if self._port is None:
                        continue
                try:
                    data = _read_available(self._port)
                except (serial.SerialException, OSError) as exc:
                    yield from self._fresh(self._lost(exc))
                    continue
                now = time.monotonic()
                if data:
                    if self.on_data is not None:
                        self.on_data(data, now)
                    self.stats.bytes += len(data)
                    self.stats.last_data_mono = now
                    yield from self._fresh(self.reader.feed(data, now))
                else:
                    # a quiet line: a binary header waiting for its frame is judged by the clock too
                    yield from self._fresh(self.reader.feed(b"", now))
                    since = self.reader.epoch_open_since()
                    if since is not None and now - since > self._idle_s:
                        self.reader.close_epoch()
                yield from self._fresh(self.reader.take_fixes())
        finally:  # also when the consumer stops iterating
            self.close()

    def sentences(self, stop: threading.Event) -> Iterator[Sentence]:
        return (e for e in self.events(stop) if isinstance(e, Sentence))

    def fixes(self, stop: threading.Event) -> Iterator[GpsFix]:
        return (e for e in self.events(stop) if isinstance(e, GpsFix))

    def close(self) -> None:
        if self._port is not None:
            try:
                self._port.close()
            except (serial.SerialException, OSError):
                pass
            self._port = None
        self.stats.state = "closed"

    # -- internals -------------------------------------------------------------------

    def _fresh(self, events) -> Iterator[Sentence | GpsFix]:
        """``events`` less the stale fixes and GGA sentences (see the module docstring)."""
        max_age = self.config.max_age_s
        for event in events:
            if max_age is not None and isinstance(event, (GpsFix, GGA)):
                age = self._age(event, max_age)
                if age > max_age:
                    if isinstance(event, GpsFix):
                        self.stats.stale_epochs += 1
                    else:
                        self.stats.stale_sentences += 1
                    self.stats.max_stale_s = max(self.stats.max_stale_s, age)
                    continue
            yield event

    def _age(self, event: GpsFix | GGA, max_age: float) -> float:
        """The older of: time since its (last) sentence was read, and its first sentence's
        lateness on the link (a GGA and its epoch carry the same receiver time and arrival)."""
        if isinstance(event, GGA):
            tod, done = event.time, event.t_mono
        else:
            tod, done = event.time_of_day, event.t_mono_last
        lag = time.monotonic() - done if done is not None else 0.0
        if tod is None or event.t_mono is None:
            return lag
        return max(lag, self._link.lateness(event.t_mono, tod, max_age))

    @property
    def _idle_s(self) -> float:
        return self.config.idle_for(self.stats.baud or 4800)

    def _open(self, baud: int) -> serial.Serial | None:
        try:
            return serial.Serial(self.config.port, baud, timeout=self.config.read_timeout_s)
        except (serial.SerialException, OSError, ValueError) as exc:
            self.stats.last_error = str(exc)
            return None

    def _candidate_bauds(self) -> list[int]:
        if self.config.baud is not None:
            return [self.config.baud]
        bauds = list(self.config.bauds)
        if self.stats.baud in bauds:  # the last good rate first after a reconnect
            bauds.remove(self.stats.baud)
            bauds.insert(0, self.stats.baud)
        return bauds

    def _connect(self, stop: threading.Event) -> Iterator[Sentence | GpsFix]:
        self.stats.state = "opening"
        for baud in self._candidate_bauds():
            if stop.is_set():
                return
            port = self._open(baud)
            if port is None:
                break  # the device is absent: no point trying other rates now
            if self.config.baud is not None:
                self._connected(port, baud)
                return
            self.stats.state = "detecting"
            self.stats.detect_attempts[baud] = self.stats.detect_attempts.get(baud, 0) + 1
            found, held = self._detect(port, stop)
            if found:
                self._connected(port, baud)
                yield from held
                return
            port.close()
            self.reader.flush()  # bytes at a wrong rate are noise; start clean
            self.reader.take_fixes()
        self.stats.state = "disconnected"
        stop.wait(self._backoff)
        self._backoff = min(self._backoff * 2, self.config.max_backoff_s)

    def _detect(self, port: serial.Serial, stop: threading.Event) -> tuple[bool, list]:
        """Listen at the port's rate; keep what arrived so that nothing is lost."""
        deadline = time.monotonic() + self.config.detect_window_s
        valid_before = self.reader.stats.valid
        held: list[Sentence] = []
        while time.monotonic() < deadline and not stop.is_set():
            try:
                data = _read_available(port)
            except (serial.SerialException, OSError) as exc:
                self.stats.last_error = str(exc)
                return False, []
            if data:
                now = time.monotonic()
                if self.on_data is not None:
                    self.on_data(data, now)
                self.stats.bytes += len(data)
                held += self.reader.feed(data, now)
                if self.reader.stats.valid - valid_before >= self.config.detect_sentences:
                    return True, held + self.reader.take_fixes()
        return False, []

    def _connected(self, port: serial.Serial, baud: int) -> None:
        self._port = port
        self._backoff = self.config.initial_backoff_s
        self.stats.state = "connected"
        self.stats.baud = baud
        self.stats.connects += 1
        log.info("GPS on %s at %d baud", self.config.port, baud)

    def _lost(self, exc: Exception) -> Iterator[Sentence | GpsFix]:
        log.warning("GPS on %s lost: %s", self.config.port, exc)
        self.stats.last_error = str(exc)
        self.stats.disconnects += 1
        self.close()
        self.stats.state = "disconnected"
        yield from self.reader.flush()  # a last sentence that ended exactly at the loss
        yield from self.reader.take_fixes()
