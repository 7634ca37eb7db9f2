"""Honeywell HMC5883L 3-axis magnetometer (I2C address 0x1E).

Register map: 0x00 configuration A (bits 6:5 samples averaged, bits 4:2 output rate,
bits 1:0 measurement mode), 0x01 configuration B (bits 7:5 gain), 0x02 mode (0
continuous, 1 single, 2/3 idle), 0x03-0x08 output X, Z, Y big-endian two's complement,
0x09 status (bit 0 RDY, bit 1 LOCK), 0x0A-0x0C identification 'H', '4', '3'.

The chip has no new-data flag in continuous mode (RDY stays set between samples), so
the driver reads once per output period, locked to the first ready edge after
configuration, and always reads all six output bytes in one transaction so that the
output registers never stay locked. The first sample after a gain change still uses
the previous gain (datasheet) and is discarded.
"""

from __future__ import annotations

from .driver import CompassDriver
from .reading import MagReading

ADDRESS = 0x1E
REG_CRA, REG_CRB, REG_MODE, REG_DATA, REG_STATUS, REG_ID = 0x00, 0x01, 0x02, 0x03, 0x09, 0x0A
IDENTIFICATION = b"H43"
STATUS_RDY, STATUS_LOCK = 0x01, 0x02
MODE_CONTINUOUS, MODE_SINGLE, MODE_IDLE = 0x00, 0x01, 0x03
OVERFLOW = -4096
COUNT_RANGE = (-2048, 2047)

GAINS = (  # (range +- gauss, LSB per gauss) for CRB gain settings 0..7
    (0.88, 1370),
    (1.3, 1090),
    (1.9, 820),
    (2.5, 660),
    (4.0, 440),
    (4.7, 390),
    (5.6, 330),
    (8.1, 230),
)
RATES_HZ = (0.75, 1.5, 3.0, 7.5, 15.0, 30.0, 75.0)
SAMPLES_AVERAGED = (1, 2, 4, 8)


def _int16_be(hi: int, lo: int) -> int:
    value = (hi << 8) | lo
    return value - 0x10000 if value & 0x8000 else value


class Hmc5883l(CompassDriver):
    """Driver. ``range_ga`` picks the smallest gain setting whose range covers it."""

    chip = "hmc5883l"
    default_address = ADDRESS

    def __init__(self, bus, address=None, *, rate_hz: float = 75.0, range_ga: float = 1.3,
                 samples_averaged: int = 8, **kwargs):
        super().__init__(bus, address, **kwargs)
        if rate_hz not in RATES_HZ:
            raise ValueError(f"HMC5883L output rate must be one of {RATES_HZ} Hz")
        if samples_averaged not in SAMPLES_AVERAGED:
            raise ValueError(f"samples averaged must be one of {SAMPLES_AVERAGED}")
        gains = [i for i, (rng, _) in enumerate(GAINS) if rng >= range_ga]
        if not gains:
            raise ValueError(f"HMC5883L range is at most {GAINS[-1][0]} gauss")
        self.rate_hz = rate_hz
        self.samples_averaged = samples_averaged
        self.gain_setting = gains[0]
        self.range_ga, self.lsb_per_gauss = GAINS[self.gain_setting]

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz

    def identify(self) -> bool:
        return self.read_block(REG_ID, 3) == IDENTIFICATION

    def _configure(self) -> None:
        cra = (SAMPLES_AVERAGED.index(self.samples_averaged) << 5) | (RATES_HZ.index(self.rate_hz) << 2)
        self.write_register(REG_CRA, cra)
        self.write_register(REG_CRB, self.gain_setting << 5)
        self.write_register(REG_MODE, MODE_CONTINUOUS)
        # The first measurement after a gain change uses the old gain: discard it.
        self._next_due = None
        self._wait_ready()
        self.read_block(REG_DATA, 6)

    def _data_ready(self) -> bool:
        return bool(self.read_register(REG_STATUS) & STATUS_RDY)

    def _read_sample(self, t: float) -> MagReading:
        raw = self.read_block(REG_DATA, 6)
        x = _int16_be(raw[0], raw[1])
        z = _int16_be(raw[2], raw[3])
        y = _int16_be(raw[4], raw[5])
        counts = (x, y, z)
        lsb = self.lsb_per_gauss
        return MagReading(
            t=t,
            counts=counts,
            gauss=(x / lsb, y / lsb, z / lsb),
            overflow=OVERFLOW in counts,
            chip=self.chip,
            lsb_per_gauss=lsb,
        )

    def impossible(self, reading: MagReading) -> str | None:
        lo, hi = COUNT_RANGE
        for axis, value in zip("xyz", reading.counts):
            if value == OVERFLOW:
                return f"{axis} overflow (-4096)"
            if not lo <= value <= hi:
                return f"{axis} = {value}, outside the HMC5883L's {lo}..{hi}"
        return None
