"""An I2C bus with emulated chips on it, offering the methods of ``smbus2.SMBus``.

Each transaction goes to the device at its address and moves that device's register
pointer exactly as the chip does, so the driver under test is the one that runs on
``/dev/i2c-N``. An absent address, or an injected fault, raises
``OSError(errno.EREMOTEIO)``, the error i2c-dev gives for a NACK.
"""

from __future__ import annotations

import errno
from collections.abc import Callable, Iterable

from .faults import NACK, STOP


class EmulatedDevice:
    """A chip's register file. Subclasses implement ``read_next`` and ``write``."""

    address = 0x00

    def set_pointer(self, register: int, now: float) -> None:
        self.pointer = register

    def fault_at(self, t: float):
        """A chip fault active at ``t`` (see :class:`MeasuringDevice`), or None."""
        return None

    def read_next(self, now: float) -> int:
        raise NotImplementedError

    def write(self, register: int, value: int, now: float) -> None:
        raise NotImplementedError


class MeasuringDevice(EmulatedDevice):
    """A sensor that measures on its own clock until its field source runs out.

    Subclasses set ``_next_measurement`` (seconds, or None when idle) and implement
    ``_measure(t)`` and ``_after_measurement(t)``, which returns the time of the next
    measurement or None. ``advance(now)`` runs every measurement due by ``now``; the bus
    calls it, through ``set_pointer``/``read_next``/``write``, at each transaction.
    ``faults``: :class:`~.faults.RegisterFault` s (freeze, stop, forced counts) that the
    subclass's ``_measure`` honours through ``fault_at(t)``; a ``stop`` skips measurements.
    """

    source = None
    _next_measurement: float | None = None
    exhausted = False
    faults: tuple = ()

    def fault_at(self, t: float):
        """The first of ``faults`` active at ``t``, or None."""
        return next((f for f in self.faults if f.active(t)), None)

    def advance(self, now: float) -> None:
        while self._next_measurement is not None and self._next_measurement <= now:
            t = self._next_measurement
            if t > self.source.t_end:
                self.exhausted = True
                self._next_measurement = None
                return
            fault = self.fault_at(t)
            if fault is None or fault.kind != STOP:
                self._measure(t)
            self._next_measurement = self._after_measurement(t)

    def set_pointer(self, register: int, now: float) -> None:
        self.advance(now)
        self.pointer = register

    def _measure(self, t: float) -> None:
        raise NotImplementedError

    def _after_measurement(self, t: float) -> float | None:
        raise NotImplementedError


FaultRule = Callable[[int, float], bool]


def fail_transactions(*bursts: tuple[int, int]) -> FaultRule:
    """Fail transactions ``start <= n < start + count`` for each (start, count)."""

    def rule(n: int, now: float) -> bool:
        return any(start <= n < start + count for start, count in bursts)

    return rule


def fail_between(*windows: tuple[float, float]) -> FaultRule:
    """Fail every transaction while the clock is inside one of the (t0, t1) windows."""

    def rule(n: int, now: float) -> bool:
        return any(t0 <= now < t1 for t0, t1 in windows)

    return rule


class EmulatedBus:
    def __init__(self, devices: Iterable[EmulatedDevice], clock: Callable[[], float], fault: FaultRule | None = None):
        self.devices = {d.address: d for d in devices}
        self.clock = clock
        self.fault = fault
        self.transactions = 0
        self.faults_injected = 0

    def _device(self, address: int) -> EmulatedDevice:
        n = self.transactions
        self.transactions += 1
        now = self.clock()
        if self.fault is not None and self.fault(n, now):
            self.faults_injected += 1
            raise OSError(errno.EREMOTEIO, "Remote I/O error (injected)")
        device = self.devices.get(address)
        if device is None:
            raise OSError(errno.EREMOTEIO, f"Remote I/O error: no device at 0x{address:02X}")
        fault = device.fault_at(now)
        if fault is not None and fault.kind == NACK:
            self.faults_injected += 1
            raise OSError(errno.EREMOTEIO, f"Remote I/O error: the chip at 0x{address:02X} does not answer (injected)")
        return device

    # -- the smbus2.SMBus methods the drivers use -----------------------------------

    def read_byte_data(self, i2c_addr: int, register: int, force=None) -> int:
        device = self._device(i2c_addr)
        now = self.clock()
        device.set_pointer(register, now)
        return device.read_next(now)

    def read_i2c_block_data(self, i2c_addr: int, register: int, length: int, force=None) -> list[int]:
        if not 1 <= length <= 32:
            raise ValueError("I2C block reads are 1 to 32 bytes")
        device = self._device(i2c_addr)
        now = self.clock()
        device.set_pointer(register, now)
        return [device.read_next(now) for _ in range(length)]

    def write_byte_data(self, i2c_addr: int, register: int, value: int, force=None) -> None:
        device = self._device(i2c_addr)
        device.write(register, value & 0xFF, self.clock())

    def write_i2c_block_data(self, i2c_addr: int, register: int, data: list[int], force=None) -> None:
        device = self._device(i2c_addr)
        now = self.clock()
        for offset, value in enumerate(data):
            device.write(register + offset, value & 0xFF, now)

    def write_byte(self, i2c_addr: int, value: int, force=None) -> None:
        """A write of the register address alone: moves the pointer."""
        self._device(i2c_addr).set_pointer(value & 0xFF, self.clock())

    def read_byte(self, i2c_addr: int, force=None) -> int:
        device = self._device(i2c_addr)
        return device.read_next(self.clock())

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
