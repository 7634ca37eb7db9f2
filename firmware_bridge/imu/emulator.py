"""Register-level emulation of the MPU-6050's accelerometer behind the smbus2 interface
(:class:`firmware_bridge.compass.emulator.EmulatedBus`), after its register map.

* Power-on and DEVICE_RESET leave the chip asleep (PWR_MGMT_1 0x40) with every register at its
  reset value; asleep it converts nothing and its output registers hold their last values.
* Awake, it samples every (1 + SMPLRT_DIV) ms (1 kHz base with DLPF_CFG 1 to 6, 8 kHz with 0
  or 7); counts are the source's specific force (m/s^2, chip axes) times the range's LSB per g,
  rounded and saturated at the int16 limits; DATA_RDY_INT is set on each sample while
  DATA_RDY_EN is, and cleared by reading INT_STATUS.
* A burst read is one transaction: the six output bytes come from one sample (the chip's
  shadow registers). The pointer increments after each byte.
"""

from __future__ import annotations

import numpy as np

from ..compass.emulator.bus import MeasuringDevice
from ..compass.emulator.faults import COUNTS, FREEZE
from .mpu6050 import (ADDRESS, DATA_RDY, G_MPS2, LSB_PER_G, PWR_RESET, PWR_SLEEP, REG_ACCEL, REG_ACCEL_CONFIG,
                      REG_CONFIG, REG_INT_ENABLE, REG_INT_STATUS, REG_PWR_MGMT_1, REG_SMPLRT_DIV, REG_WHO_AM_I)

REG_LAST = 0x75


class RecordedAccel:
    """A recording of specific force (``t_s`` (n,) s, ``mps2`` (n, 3) chip axes) held between
    samples."""

    def __init__(self, t_s, mps2):
        self.t_s = np.asarray(t_s, float)
        self.mps2 = np.asarray(mps2, float).reshape(-1, 3)
        if len(self.t_s) == 0 or len(self.t_s) != len(self.mps2):
            raise ValueError("an accelerometer recording needs one (x, y, z) per time, and at least one")
        self.t_start, self.t_end = float(self.t_s[0]), float(self.t_s[-1])

    def accel_at(self, t: float) -> np.ndarray:
        i = int(np.searchsorted(self.t_s, t, side="right")) - 1
        return self.mps2[max(i, 0)]


class StillAccel:
    """A platform at rest, tilted so that its chip's ``up`` (a vector, chip axes) points up, with
    white noise of ``noise_mg`` (milli-g, one sigma per axis; an MPU-6050 at 44 Hz: about 3)."""

    def __init__(self, up=(0.0, 0.0, 1.0), noise_mg: float = 3.0, seed: int = 0, t_end: float = float("inf")):
        up = np.asarray(up, float)
        self.force = up / np.linalg.norm(up) * G_MPS2
        self.noise_mps2 = noise_mg / 1000.0 * G_MPS2
        self._rng = np.random.default_rng(seed)
        self.t_start, self.t_end = 0.0, t_end

    def accel_at(self, t: float) -> np.ndarray:
        if not self.noise_mps2:
            return self.force
        return self.force + self._rng.normal(0.0, self.noise_mps2, 3)


class Mpu6050Emulator(MeasuringDevice):
    def __init__(self, source, now: float, address: int = ADDRESS, who_am_i: int = 0x68, faults=()):
        self.address = address
        self.source = source
        self.who_am_i = who_am_i
        self.faults = tuple(faults)
        self.measurements = 0
        self._reset(now)

    def _reset(self, now: float) -> None:
        self.regs = bytearray(REG_LAST + 1)
        self.regs[REG_PWR_MGMT_1] = PWR_SLEEP
        self.regs[REG_WHO_AM_I] = self.who_am_i
        self.pointer = 0
        self._next_measurement = None

    @property
    def period_s(self) -> float:
        base = 8000.0 if self.regs[REG_CONFIG] & 0x07 in (0, 7) else 1000.0
        return (1 + self.regs[REG_SMPLRT_DIV]) / base

    def _awake(self) -> bool:
        return not self.regs[REG_PWR_MGMT_1] & PWR_SLEEP

    def _after_measurement(self, t: float) -> float | None:
        return t + self.period_s if self._awake() else None

    def _measure(self, t: float) -> None:
        self.measurements += 1
        lsb = LSB_PER_G[(self.regs[REG_ACCEL_CONFIG] >> 3) & 0x03]
        counts = np.clip(np.rint(np.asarray(self.source.accel_at(t)) / G_MPS2 * lsb), -32768, 32767).astype(int)
        fault = self.fault_at(t)
        if fault is not None and fault.kind == COUNTS:
            counts = fault.apply(counts)
        if fault is None or fault.kind != FREEZE:
            for i, value in enumerate(counts):
                raw = int(value) & 0xFFFF
                self.regs[REG_ACCEL + 2 * i] = raw >> 8
                self.regs[REG_ACCEL + 2 * i + 1] = raw & 0xFF
        if self.regs[REG_INT_ENABLE] & DATA_RDY:
            self.regs[REG_INT_STATUS] |= DATA_RDY

    # -- bus side --------------------------------------------------------------------

    def read_next(self, now: float) -> int:
        reg = self.pointer               # no advance within a burst: its bytes are one sample
        self.pointer = min(reg + 1, REG_LAST)
        if reg > REG_LAST:
            return 0
        value = self.regs[reg]
        if reg == REG_INT_STATUS:
            self.regs[REG_INT_STATUS] = 0
        return value

    def write(self, register: int, value: int, now: float) -> None:
        self.advance(now)
        self.pointer = register
        if register == REG_PWR_MGMT_1:
            if value & PWR_RESET:
                self._reset(now)
                return
            was_awake = self._awake()
            self.regs[REG_PWR_MGMT_1] = value & 0x7F
            if self._awake() and not was_awake:
                self._next_measurement = now + self.period_s
            elif not self._awake():
                self._next_measurement = None
        elif register in (REG_SMPLRT_DIV, REG_CONFIG, REG_ACCEL_CONFIG, REG_INT_ENABLE):
            self.regs[register] = value
        # output, status and identity registers are read-only
