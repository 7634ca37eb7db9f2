"""What the HMC5883L and QMC5883L drivers share: retried transactions, health,
recovery after bus errors, and pacing reads to the chip's output rate.

``read()`` never raises a bus error: it returns a ``MagReading`` or None and keeps
``health`` up to date. After ``offline_after`` failed reads in a row the driver
re-identifies and re-configures the chip before reading again (a brown-out resets
its registers), backing off between attempts up to ``max_backoff_s``.

Every sample is judged before it is handed out: counts the chip cannot give (saturation,
overflow codes, values outside its ADC range) make the reading refused (returned with
``overflow`` True and ``problem`` saying why, health ``invalid``, counted in
``health.refused_samples``); ``frozen_after`` identical raw triples in a row mean the
output registers stopped updating (health ``frozen``, counted in ``health.frozen_samples``;
the readings are returned as read, so that whoever consumes them can see it too). A real
HMC5883L's longest run of identical triples is 3 (26 recordings, 139,406 samples, 3 % of
consecutive pairs equal), so 20 never flags a live chip.

Time comes from ``clock`` and waiting from ``sleep`` (seconds): the host's
``time.monotonic`` and ``time.sleep`` on the robot, a shared virtual clock in replay.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import replace

from .bus import SMBusLike
from .health import ABSENT, DEGRADED, FAILED, FROZEN, INVALID, OFFLINE, OK, BusError, Health
from .reading import MagReading


class DataTimeout(BusError):
    """The chip answered, but no new sample became ready in time."""


FROZEN_AFTER = 20   # identical raw samples in a row that mean frozen registers (a real chip: at most 3)


class CompassDriver:
    chip = "?"
    default_address = 0

    def __init__(
        self,
        bus: SMBusLike,
        address: int | None = None,
        *,
        retries: int = 3,
        retry_delay_s: float = 0.002,
        offline_after: int = 5,
        max_backoff_s: float = 1.0,
        frozen_after: int = FROZEN_AFTER,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ):
        self.bus = bus
        self.address = self.default_address if address is None else address
        self.retries = retries
        self.retry_delay_s = retry_delay_s
        self.offline_after = offline_after
        self.max_backoff_s = max_backoff_s
        self.frozen_after = frozen_after
        self.clock = clock
        self.sleep = sleep
        self.health = Health()
        self.samples_read = 0
        self._configured = False
        self._next_due: float | None = None
        self._recover_at = 0.0
        self._backoff = 0.05
        self._last_counts: tuple | None = None
        self._identical = 0

    # -- to be provided by each chip -------------------------------------------------

    @property
    def period_s(self) -> float:
        raise NotImplementedError

    def identify(self) -> bool:
        """Read the identification registers; True if this chip answers."""
        raise NotImplementedError

    def _configure(self) -> None:
        raise NotImplementedError

    def _data_ready(self) -> bool:
        raise NotImplementedError

    def _read_sample(self, t: float) -> MagReading:
        raise NotImplementedError

    def impossible(self, reading: MagReading) -> str | None:
        """Why this sample's counts cannot come from a working chip, or None."""
        raise NotImplementedError

    # -- bus transactions with retries -----------------------------------------------

    def _xfer(self, fn, *args):
        last: OSError | None = None
        for attempt in range(self.retries + 1):
            try:
                return fn(self.address, *args)
            except OSError as exc:
                last = exc
                if attempt < self.retries:
                    self.health.total_retries += 1
                    self.sleep(self.retry_delay_s)
        raise BusError(f"{self.chip} at 0x{self.address:02X}: {last}")

    def read_register(self, register: int) -> int:
        return self._xfer(self.bus.read_byte_data, register)

    def write_register(self, register: int, value: int) -> None:
        self._xfer(self.bus.write_byte_data, register, value)

    def read_block(self, register: int, length: int) -> bytes:
        return bytes(self._xfer(self.bus.read_i2c_block_data, register, length))

    # -- lifecycle -------------------------------------------------------------------

    def start(self) -> bool:
        """Identify and configure the chip. False (and health 'absent' or 'failed')
        if it does not answer; ``read()`` keeps trying to bring it up."""
        ok = self._bring_up()
        if ok:
            self.health.set(OK, self.clock())
        return ok

    def _bring_up(self) -> bool:
        now = self.clock()
        try:
            if not self.identify():
                self.health.last_error = f"no {self.chip} identification at 0x{self.address:02X}"
                self.health.set(ABSENT if not self._configured else OFFLINE, now)
                return False
            self._next_due = None
            self._configure()
        except BusError as exc:
            self.health.last_error = str(exc)
            self.health.set(ABSENT if self.health.state == ABSENT else OFFLINE, now)
            return False
        self._configured = True
        return True

    def read(self) -> MagReading | None:
        """The next sample, or None (see ``health``). Waits for the chip's output period."""
        needs_bring_up = not self._configured or self.health.state in (OFFLINE, ABSENT)
        if needs_bring_up:
            now = self.clock()
            if now < self._recover_at:
                self.sleep(min(self._recover_at - now, self.period_s))
                return None
            if not self._bring_up():
                self._recover_at = self.clock() + self._backoff
                self._backoff = min(self._backoff * 2, self.max_backoff_s)
                self._failed(self.health.last_error or "bring-up failed")
                return None
            self._backoff = 0.05
        retries_before = self.health.total_retries
        try:
            self._wait_until_due()
            self._wait_ready()
            reading = self._read_sample(self.clock())
        except BusError as exc:
            self._failed(str(exc))
            return None
        if self.health.state in (FAILED, OFFLINE):
            self.health.recoveries += 1
        self.health.consecutive_failures = 0
        self.samples_read += 1
        return self._judge(reading, self.health.total_retries > retries_before)

    def _judge(self, reading: MagReading, retried: bool) -> MagReading:
        """Refuse impossible counts, notice frozen registers, set health (see the module)."""
        h = self.health
        self._identical = self._identical + 1 if reading.counts == self._last_counts else 1
        self._last_counts = reading.counts
        problem = self.impossible(reading)
        if problem is not None:
            h.refused_samples += 1
            h.last_error = f"sample refused: {problem}"
            h.set(INVALID, reading.t)
            return replace(reading, overflow=True, problem=problem)
        if self._identical >= self.frozen_after:
            h.frozen_samples += 1
            h.last_error = f"{self._identical} identical samples in a row: output registers frozen"
            h.set(FROZEN, reading.t)
            return reading
        h.set(DEGRADED if retried else OK, reading.t)
        return reading

    def _failed(self, message: str) -> None:
        h = self.health
        h.total_failures += 1
        h.consecutive_failures += 1
        h.last_error = message
        if h.state == ABSENT:
            pass  # never identified: it stays absent until it answers
        elif h.consecutive_failures >= self.offline_after:
            h.set(OFFLINE, self.clock())
        else:
            h.set(FAILED, self.clock())
        self._next_due = self.clock() + self.period_s  # try again a period later

    # -- pacing ----------------------------------------------------------------------

    def _wait_until_due(self) -> None:
        if self._next_due is None:
            return
        now = self.clock()
        if now < self._next_due:
            self.sleep(self._next_due - now)

    def _wait_ready(self) -> None:
        """Poll the ready flag every millisecond, for at most three periods."""
        timeout = 3 * self.period_s + 0.01
        start = self.clock()
        while not self._data_ready():
            if self.clock() - start > timeout:
                raise DataTimeout(f"{self.chip}: no data ready within {timeout:.3f} s")
            self.sleep(0.001)
        now = self.clock()
        period = self.period_s
        if self._next_due is None or now - self._next_due > period:
            self._next_due = now + period  # (re)lock the schedule to this ready edge
        else:
            self._next_due += period
