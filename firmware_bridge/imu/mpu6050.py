"""InvenSense MPU-6050 accelerometer (I2C address 0x68, 0x69 with AD0 high), after its register
map (RM-MPU-6000A-00 rev 4.2). Only the accelerometer is used: the gravity it measures at rest
gives the platform's roll and pitch, for the compass's tilt compensation.

Registers: 0x19 SMPLRT_DIV (sample rate = 1 kHz / (1 + div) with the low-pass filter on);
0x1A CONFIG (bits 2:0 DLPF_CFG: 3 is 44 Hz on the accelerometer); 0x1C ACCEL_CONFIG (bits 4:3
AFS_SEL: +-2/4/8/16 g, 16384/8192/4096/2048 LSB per g); 0x38 INT_ENABLE (bit 0 DATA_RDY_EN);
0x3A INT_STATUS (bit 0 DATA_RDY_INT, cleared by reading it); 0x3B-0x40 ACCEL_XOUT_H..ZOUT_L,
big-endian two's complement; 0x6B PWR_MGMT_1 (bit 7 DEVICE_RESET, bit 6 SLEEP, set at power-on,
bits 2:0 CLKSEL); 0x75 WHO_AM_I (0x68 on an MPU-6050 whatever AD0 is; 0x70 MPU-6500, 0x71
MPU-9250, 0x73 MPU-9255, whose accelerometer registers are the same).

The counts are the specific force in the chip's axes (at rest, +1 g on the axis pointing up).
A sample with an axis at the int16 limit is refused as saturated (the platform was hit harder
than the range). Retries, health, recovery after a brown-out and pacing to the output rate are
the compass drivers' (:class:`firmware_bridge.compass.driver.CompassDriver`: one I2C sensor
machinery for both).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..compass.driver import CompassDriver
from ..compass.health import BusError

ADDRESS = 0x68
REG_SMPLRT_DIV, REG_CONFIG, REG_ACCEL_CONFIG, REG_INT_ENABLE, REG_INT_STATUS, REG_ACCEL = (
    0x19, 0x1A, 0x1C, 0x38, 0x3A, 0x3B)
REG_PWR_MGMT_1, REG_WHO_AM_I = 0x6B, 0x75
PWR_RESET, PWR_SLEEP, CLK_PLL_X = 0x80, 0x40, 0x01
DATA_RDY = 0x01
DLPF_44HZ = 3
WHO_AM_I = {0x68: "MPU-6050", 0x70: "MPU-6500", 0x71: "MPU-9250", 0x73: "MPU-9255"}
RANGES_G = (2.0, 4.0, 8.0, 16.0)
LSB_PER_G = (16384.0, 8192.0, 4096.0, 2048.0)
G_MPS2 = 9.80665
BASE_RATE_HZ = 1000.0           # the sample-rate divider's input with the low-pass filter on


def rate_divider(rate_hz: float) -> int:
    """SMPLRT_DIV for an output rate (Hz): 1 kHz / (1 + div) must be ``rate_hz`` exactly."""
    div = BASE_RATE_HZ / rate_hz - 1.0
    if not (0 <= div <= 255 and abs(div - round(div)) < 1e-9):
        raise ValueError(f"MPU-6050 output rate must be 1000 / (1 + n) Hz for n in 0..255 (e.g. 100, 50, 200), "
                         f"not {rate_hz}")
    return int(round(div))


def _int16_be(hi: int, lo: int) -> int:
    value = (hi << 8) | lo
    return value - 0x10000 if value & 0x8000 else value


@dataclass(frozen=True)
class AccelReading:
    """A sample as the driver read it: ``t`` (s, the driver's clock), ``counts`` (x, y, z of the
    chip), ``mps2`` the specific force (m/s^2, chip axes; at rest it points up, +9.81), refused
    when ``overflow`` (``problem`` says why)."""

    t: float
    counts: tuple[int, int, int]
    mps2: tuple[float, float, float]
    overflow: bool
    chip: str
    lsb_per_g: float
    problem: str | None = None

    @property
    def vector_mps2(self) -> np.ndarray:
        return np.asarray(self.mps2, dtype=float)


class Mpu6050(CompassDriver):
    chip = "mpu6050"
    default_address = ADDRESS

    def __init__(self, bus, address=None, *, rate_hz: float = 100.0, range_g: float = 2.0, **kwargs):
        super().__init__(bus, address, **kwargs)
        if range_g not in RANGES_G:
            raise ValueError(f"MPU-6050 range must be one of {RANGES_G} g")
        self.divider = rate_divider(rate_hz)
        self.rate_hz = rate_hz
        self.range_setting = RANGES_G.index(range_g)
        self.range_g, self.lsb_per_g = range_g, LSB_PER_G[self.range_setting]
        self.model: str | None = None      # what WHO_AM_I said

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz

    def identify(self) -> bool:
        self.model = WHO_AM_I.get(self.read_register(REG_WHO_AM_I))
        return self.model is not None

    def _configure(self) -> None:
        self.write_register(REG_PWR_MGMT_1, PWR_RESET)
        self.sleep(0.1)                                    # the reset takes up to 100 ms
        self.write_register(REG_PWR_MGMT_1, CLK_PLL_X)     # awake, on the gyro's PLL
        self.write_register(REG_CONFIG, DLPF_44HZ)
        self.write_register(REG_SMPLRT_DIV, self.divider)
        self.write_register(REG_ACCEL_CONFIG, self.range_setting << 3)
        self.write_register(REG_INT_ENABLE, DATA_RDY)
        if self.read_register(REG_PWR_MGMT_1) & PWR_SLEEP or \
                self.read_register(REG_ACCEL_CONFIG) != self.range_setting << 3:
            raise BusError("MPU-6050 did not keep its configuration")

    def _data_ready(self) -> bool:
        return bool(self.read_register(REG_INT_STATUS) & DATA_RDY)

    def _read_sample(self, t: float) -> AccelReading:
        raw = self.read_block(REG_ACCEL, 6)
        counts = (_int16_be(raw[0], raw[1]), _int16_be(raw[2], raw[3]), _int16_be(raw[4], raw[5]))
        scale = G_MPS2 / self.lsb_per_g
        return AccelReading(t=t, counts=counts, mps2=tuple(c * scale for c in counts), overflow=False,
                            chip=self.chip, lsb_per_g=self.lsb_per_g)

    def impossible(self, reading: AccelReading) -> str | None:
        for axis, value in zip("xyz", reading.counts):
            if value in (-32768, 32767):
                return f"{axis} = {value}: saturated at +-{self.range_g:g} g"
        if not any(reading.counts):
            return "all axes 0: the chip is asleep or not converting"
        return None
