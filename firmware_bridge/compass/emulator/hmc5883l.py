"""Register-level emulation of the HMC5883L, after the Honeywell datasheet.

* Measurements happen on the chip's own schedule: every output period in continuous
  mode (from the mode write), once 6 ms after a single-measurement request, never in
  idle. Power-on mode is single measurement, as on the real chip.
* Each measurement converts the field (gauss) at the gain in force to counts; an axis
  outside -2048..2047 reads -4096 (overflow) until a later valid measurement. A gain
  change takes effect one measurement late, as the datasheet warns.
* Reading some but not all six output registers, or reading the mode register, sets
  LOCK: new measurements are then dropped until all six are read, the mode or
  configuration A is written.
* RDY is set when new data are placed, reads clear for 250 us around each update, stays
  set in continuous mode and is cleared by reading the data in single mode.
* The register pointer increments after each byte read and wraps from 12 to 0.
* ``faults`` (:mod:`.faults`): frozen output registers, a stopped chip, forced counts.
"""

from __future__ import annotations

import numpy as np

from ..hmc5883l import (
    ADDRESS,
    COUNT_RANGE,
    GAINS,
    IDENTIFICATION,
    MODE_CONTINUOUS,
    MODE_IDLE,
    MODE_SINGLE,
    OVERFLOW,
    RATES_HZ,
    REG_CRA,
    REG_CRB,
    REG_DATA,
    REG_ID,
    REG_MODE,
    REG_STATUS,
    STATUS_LOCK,
    STATUS_RDY,
)
from .bus import MeasuringDevice
from .faults import COUNTS, FREEZE

SINGLE_MEASUREMENT_S = 0.006
RDY_LOW_S = 250e-6


class Hmc5883lEmulator(MeasuringDevice):
    address = ADDRESS

    def __init__(self, source, now: float, faults=()):
        self.source = source
        self.faults = tuple(faults)
        self.regs = bytearray(13)
        self.regs[REG_CRA] = 0x10  # 1 sample, 15 Hz, normal measurement
        self.regs[REG_CRB] = 0x20  # gain 1 (1090 LSB/gauss)
        self.regs[REG_MODE] = MODE_SINGLE
        self.regs[REG_ID : REG_ID + 3] = IDENTIFICATION
        self.pointer = 0
        self.gain_in_force = 1
        self.rdy = False
        self._rdy_low_until = -np.inf
        self._locked = False
        self._read_mask = 0
        self._next_measurement: float | None = None
        self.measurements = 0
        self.dropped_while_locked = 0
        self._schedule(now)

    # -- timing ----------------------------------------------------------------------

    @property
    def period_s(self) -> float:
        rate_bits = (self.regs[REG_CRA] >> 2) & 0x07
        return 1.0 / RATES_HZ[min(rate_bits, len(RATES_HZ) - 1)]

    def _schedule(self, now: float) -> None:
        mode = self.regs[REG_MODE] & 0x03
        if mode == MODE_CONTINUOUS:
            self._next_measurement = now + self.period_s
        elif mode == MODE_SINGLE:
            self._next_measurement = now + SINGLE_MEASUREMENT_S
        else:
            self._next_measurement = None

    def _after_measurement(self, t: float) -> float | None:
        if self.regs[REG_MODE] & 0x03 == MODE_CONTINUOUS:
            return t + self.period_s
        self.regs[REG_MODE] = MODE_IDLE  # a single measurement ends in idle
        return None

    def _measure(self, t: float) -> None:
        self.measurements += 1
        lsb = GAINS[self.gain_in_force][1]
        self.gain_in_force = self.regs[REG_CRB] >> 5  # a new gain applies from the next one
        if self._locked:
            self.dropped_while_locked += 1
            return
        counts = np.rint(np.asarray(self.source.field_at(t)) * lsb).astype(int)
        lo, hi = COUNT_RANGE
        counts = [int(c) if lo <= c <= hi else OVERFLOW for c in counts]
        fault = self.fault_at(t)
        if fault is not None and fault.kind == COUNTS:
            counts = fault.apply(counts)
        if fault is None or fault.kind != FREEZE:
            x, y, z = counts
            for i, value in enumerate((x, z, y)):  # register order X, Z, Y
                raw = value & 0xFFFF
                self.regs[REG_DATA + 2 * i] = raw >> 8
                self.regs[REG_DATA + 2 * i + 1] = raw & 0xFF
        self.rdy = True
        self._rdy_low_until = t + RDY_LOW_S
        self._read_mask = 0

    # -- bus side --------------------------------------------------------------------

    def read_next(self, now: float) -> int:
        self.advance(now)
        reg = self.pointer
        self.pointer = 0 if reg >= 12 else reg + 1
        if reg == REG_STATUS:
            rdy = self.rdy and now >= self._rdy_low_until
            return (STATUS_LOCK if self._locked else 0) | (STATUS_RDY if rdy else 0)
        if reg > 12:
            return 0
        value = self.regs[reg]
        if REG_DATA <= reg < REG_DATA + 6:
            self._read_mask |= 1 << (reg - REG_DATA)
            if self._read_mask == 0x3F:
                self._locked = False
                self._read_mask = 0
                if self.regs[REG_MODE] & 0x03 != MODE_CONTINUOUS:
                    self.rdy = False
            else:
                self._locked = True
        elif reg == REG_MODE:
            self._locked = True
        return value

    def write(self, register: int, value: int, now: float) -> None:
        self.advance(now)
        self.pointer = register
        if register == REG_CRA:
            self.regs[REG_CRA] = value & 0x7F
            self._unlock()
            if self.regs[REG_MODE] & 0x03 == MODE_CONTINUOUS:
                self._schedule(now)
        elif register == REG_CRB:
            self.regs[REG_CRB] = value & 0xE0
        elif register == REG_MODE:
            self.regs[REG_MODE] = value & 0x03
            self._unlock()
            self.rdy = False
            self._schedule(now)
        # the output, status and identification registers are read-only

    def _unlock(self) -> None:
        self._locked = False
        self._read_mask = 0
