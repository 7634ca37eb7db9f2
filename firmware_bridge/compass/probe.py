"""Find which compass chip is on a bus, by its address and identification registers."""

from __future__ import annotations

from .bus import SMBusLike
from .driver import CompassDriver
from .health import BusError
from .hmc5883l import Hmc5883l
from .qmc5883l import Qmc5883l

DRIVERS = {"hmc5883l": Hmc5883l, "qmc5883l": Qmc5883l}


def make_driver(chip: str, bus: SMBusLike, **options) -> CompassDriver:
    try:
        cls = DRIVERS[chip]
    except KeyError:
        raise ValueError(f"unknown compass chip {chip!r}; choose from {sorted(DRIVERS)}") from None
    return cls(bus, **options)


def probe_compass(bus: SMBusLike, **options) -> CompassDriver | None:
    """The driver of the first chip that identifies itself: HMC5883L at 0x1E ('H43'),
    then QMC5883L at 0x0D (chip id 0xFF). None if neither answers. ``options`` go to
    the driver's constructor of the chip found (rates and ranges differ per chip, so
    pass only the shared ones: retries, clock, sleep...)."""
    for cls in (Hmc5883l, Qmc5883l):
        driver = cls(bus, **options)
        try:
            if driver.identify():
                return driver
        except BusError:
            continue
    return None
