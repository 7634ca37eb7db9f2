"""Register-level emulation of the QMC5883L, after the QST datasheet.

* Continuous mode measures every output period from the control 1 write; standby
  never does. Power-on and soft reset leave the chip in standby.
* Counts are field (gauss) times 12000 (2 G range) or 3000 (8 G range), saturating at
  -32768..32767, in which case OVL is set for that measurement.
* DRDY is set when new data are placed and cleared, with DOR, by reading any output
  register. DOR is set when a measurement overwrites data nobody read. Once reading of
  the output has begun, new data are held back until register 0x05 has been read.
* The pointer increments after each byte; with roll-over enabled (control 2 bit 6) it
  wraps from 0x06 back to 0x00.
* ``faults`` (:mod:`.faults`): frozen output registers, a stopped chip, forced counts.
"""

from __future__ import annotations

import numpy as np

from ..qmc5883l import (
    ADDRESS,
    CHIP_ID,
    CTRL2_ROLL_OVER,
    CTRL2_SOFT_RESET,
    MODE_CONTINUOUS,
    RANGES,
    RATES_HZ,
    REG_CHIP_ID,
    REG_CTRL1,
    REG_CTRL2,
    REG_DATA,
    REG_SET_RESET,
    REG_STATUS,
    REG_TEMP,
    STATUS_DOR,
    STATUS_DRDY,
    STATUS_OVL,
)
from .bus import MeasuringDevice
from .faults import COUNTS, FREEZE

REG_LAST = 0x0D


class Qmc5883lEmulator(MeasuringDevice):
    address = ADDRESS

    def __init__(self, source, now: float, temperature_counts: int = 2500, faults=()):
        self.source = source
        self.faults = tuple(faults)
        self.temperature_counts = temperature_counts
        self.measurements = 0
        self.held_back = 0
        self._reset(now)

    def _reset(self, now: float) -> None:
        self.regs = bytearray(REG_LAST + 1)
        self.regs[0x0C] = 0x01
        self.regs[REG_CHIP_ID] = CHIP_ID
        temp = self.temperature_counts & 0xFFFF
        self.regs[REG_TEMP], self.regs[REG_TEMP + 1] = temp & 0xFF, temp >> 8
        self.pointer = 0
        self._reading = False
        self._next_measurement: float | None = None

    @property
    def period_s(self) -> float:
        return 1.0 / RATES_HZ[(self.regs[REG_CTRL1] >> 2) & 0x03]

    @property
    def lsb_per_gauss(self) -> float:
        return RANGES[(self.regs[REG_CTRL1] >> 4) & 0x01][1]

    def _continuous(self) -> bool:
        return self.regs[REG_CTRL1] & 0x03 == MODE_CONTINUOUS

    def _after_measurement(self, t: float) -> float | None:
        return t + self.period_s

    def _measure(self, t: float) -> None:
        self.measurements += 1
        if self._reading:  # output locked until 0x05 is read
            self.held_back += 1
            return
        counts = np.rint(np.asarray(self.source.field_at(t)) * self.lsb_per_gauss).astype(int)
        overflow = bool(np.any(counts > 32767) or np.any(counts < -32768))
        counts = np.clip(counts, -32768, 32767)
        fault = self.fault_at(t)
        if fault is not None and fault.kind == COUNTS:
            counts = fault.apply(counts)
        if fault is None or fault.kind != FREEZE:
            for i, value in enumerate(counts):
                raw = int(value) & 0xFFFF
                self.regs[REG_DATA + 2 * i] = raw & 0xFF
                self.regs[REG_DATA + 2 * i + 1] = raw >> 8
        status = self.regs[REG_STATUS]
        dor = STATUS_DOR if status & STATUS_DRDY else 0
        self.regs[REG_STATUS] = STATUS_DRDY | dor | (STATUS_OVL if overflow else 0)

    # -- bus side --------------------------------------------------------------------

    def read_next(self, now: float) -> int:
        self.advance(now)
        reg = self.pointer
        roll = self.regs[REG_CTRL2] & CTRL2_ROLL_OVER
        if roll and reg >= REG_STATUS:
            self.pointer = REG_DATA
        else:
            self.pointer = 0 if reg >= REG_LAST else reg + 1
        if reg > REG_LAST:
            return 0
        value = self.regs[reg]
        if REG_DATA <= reg <= REG_DATA + 5:
            self.regs[REG_STATUS] &= ~(STATUS_DRDY | STATUS_DOR) & 0xFF
            self._reading = reg != REG_DATA + 5
        return value

    def write(self, register: int, value: int, now: float) -> None:
        self.advance(now)
        self.pointer = register
        if register == REG_CTRL2:
            if value & CTRL2_SOFT_RESET:
                self._reset(now)
                return
            self.regs[REG_CTRL2] = value & (CTRL2_ROLL_OVER | 0x01)
        elif register == REG_CTRL1:
            self.regs[REG_CTRL1] = value
            self._reading = False
            self._next_measurement = now + self.period_s if self._continuous() else None
        elif register == REG_SET_RESET:
            self.regs[REG_SET_RESET] = value
        # output, status, temperature and id registers are read-only
