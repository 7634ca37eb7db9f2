"""One magnetometer sample, in the chip's own axes."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

GAUSS_TO_UT = 100.0  # 1 gauss = 100 microtesla


@dataclass(frozen=True)
class MagReading:
    """A sample as the driver read it.

    ``t`` is the driver's clock (seconds; host monotonic on the robot, virtual in
    replay) when the sample was read. ``counts`` are the raw signed register values
    per axis (x, y, z of the chip, whatever the register order), ``gauss`` the same
    scaled by the configured sensitivity. ``overflow`` is True when the sample is refused:
    an axis saturated (HMC5883L -4096, QMC5883L OVL flag or the int16 limits) or read counts
    the chip cannot give (an HMC5883L axis outside -2048..2047); ``problem`` says which. Such
    a sample must not be used for heading (the driver counts it in
    ``health.refused_samples``).
    """

    t: float
    counts: tuple[int, int, int]
    gauss: tuple[float, float, float]
    overflow: bool
    chip: str
    lsb_per_gauss: float
    problem: str | None = None

    @property
    def microtesla(self) -> np.ndarray:
        return np.asarray(self.gauss) * GAUSS_TO_UT

    @property
    def vector_gauss(self) -> np.ndarray:
        return np.asarray(self.gauss, dtype=float)
