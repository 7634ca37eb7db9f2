"""I2C magnetometers: HMC5883L and QMC5883L drivers over smbus2, and their emulators."""

from .driver import CompassDriver
from .health import Health
from .hmc5883l import Hmc5883l
from .probe import DRIVERS, make_driver, probe_compass
from .qmc5883l import Qmc5883l
from .reading import MagReading

__all__ = ["DRIVERS", "CompassDriver", "Health", "Hmc5883l", "MagReading", "Qmc5883l", "make_driver", "probe_compass"]
