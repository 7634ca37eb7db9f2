"""QST QMC5883L 3-axis magnetometer (I2C address 0x0D), often sold as "HMC5883L".

Register map: 0x00-0x05 output X, Y, Z little-endian two's complement; 0x06 status
(bit 0 DRDY, bit 1 OVL overflow, bit 2 DOR data skipped); 0x07-0x08 temperature;
0x09 control 1 (bits 7:6 over-sample ratio 512/256/128/64, bits 5:4 range 2 G / 8 G,
bits 3:2 output rate 10/50/100/200 Hz, bits 1:0 mode standby/continuous); 0x0A
control 2 (bit 7 soft reset, bit 6 pointer roll-over, bit 0 interrupt disable);
0x0B set/reset period (0x01 as the datasheet asks); 0x0D chip id 0xFF.

Unlike the HMC5883L it has a real new-data flag: DRDY is cleared by reading the output,
so the driver polls it. DOR counts samples the host was too slow to read.
"""

from __future__ import annotations

from .driver import CompassDriver
from .health import BusError
from .reading import MagReading

ADDRESS = 0x0D
REG_DATA, REG_STATUS, REG_TEMP, REG_CTRL1, REG_CTRL2, REG_SET_RESET, REG_CHIP_ID = (
    0x00, 0x06, 0x07, 0x09, 0x0A, 0x0B, 0x0D)
CHIP_ID = 0xFF
STATUS_DRDY, STATUS_OVL, STATUS_DOR = 0x01, 0x02, 0x04
CTRL2_SOFT_RESET, CTRL2_ROLL_OVER, CTRL2_INT_DISABLE = 0x80, 0x40, 0x01
MODE_STANDBY, MODE_CONTINUOUS = 0x00, 0x01

OVERSAMPLE = (512, 256, 128, 64)
RANGES = ((2.0, 12000), (8.0, 3000))  # (range +- gauss, LSB per gauss)
RATES_HZ = (10.0, 50.0, 100.0, 200.0)


def _int16_le(lo: int, hi: int) -> int:
    value = (hi << 8) | lo
    return value - 0x10000 if value & 0x8000 else value


class Qmc5883l(CompassDriver):
    chip = "qmc5883l"
    default_address = ADDRESS

    def __init__(self, bus, address=None, *, rate_hz: float = 50.0, range_ga: float = 2.0,
                 oversample: int = 512, **kwargs):
        super().__init__(bus, address, **kwargs)
        if rate_hz not in RATES_HZ:
            raise ValueError(f"QMC5883L output rate must be one of {RATES_HZ} Hz")
        if oversample not in OVERSAMPLE:
            raise ValueError(f"over-sample ratio must be one of {OVERSAMPLE}")
        ranges = [i for i, (rng, _) in enumerate(RANGES) if rng >= range_ga]
        if not ranges:
            raise ValueError("QMC5883L range is at most 8 gauss")
        self.rate_hz = rate_hz
        self.oversample = oversample
        self.range_setting = ranges[0]
        self.range_ga, self.lsb_per_gauss = RANGES[self.range_setting]
        self.skipped = 0  # samples the chip overwrote before we read them (DOR)
        self._status = 0

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz

    def identify(self) -> bool:
        return self.read_register(REG_CHIP_ID) == CHIP_ID

    def _configure(self) -> None:
        self.write_register(REG_CTRL2, CTRL2_SOFT_RESET)
        self.sleep(0.001)
        self.write_register(REG_SET_RESET, 0x01)
        self.write_register(REG_CTRL2, CTRL2_INT_DISABLE)
        ctrl1 = (
            (OVERSAMPLE.index(self.oversample) << 6)
            | (self.range_setting << 4)
            | (RATES_HZ.index(self.rate_hz) << 2)
            | MODE_CONTINUOUS
        )
        self.write_register(REG_CTRL1, ctrl1)
        if self.read_register(REG_CTRL1) != ctrl1:
            raise BusError("QMC5883L did not keep its configuration")

    def _data_ready(self) -> bool:
        self._status = self.read_register(REG_STATUS)
        return bool(self._status & STATUS_DRDY)

    def _read_sample(self, t: float) -> MagReading:
        raw = self.read_block(REG_DATA, 6)
        if self._status & STATUS_DOR:
            self.skipped += 1
        counts = (_int16_le(raw[0], raw[1]), _int16_le(raw[2], raw[3]), _int16_le(raw[4], raw[5]))
        lsb = self.lsb_per_gauss
        return MagReading(
            t=t,
            counts=counts,
            gauss=tuple(c / lsb for c in counts),
            overflow=bool(self._status & STATUS_OVL),
            chip=self.chip,
            lsb_per_gauss=lsb,
        )

    def impossible(self, reading: MagReading) -> str | None:
        if reading.overflow:
            return "overflow flag (OVL) set"
        for axis, value in zip("xyz", reading.counts):
            if value in (-32768, 32767):
                return f"{axis} = {value}: saturated at the int16 limit"
        return None

    def read_temperature_counts(self) -> int:
        """Raw temperature (about 100 LSB per degree C, offset uncalibrated)."""
        raw = self.read_block(REG_TEMP, 2)
        return _int16_le(raw[0], raw[1])
