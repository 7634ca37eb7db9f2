"""Register-level emulators of the compass chips behind the smbus2 interface."""

from .bus import EmulatedBus, EmulatedDevice, fail_between, fail_transactions
from .clock import VirtualClock
from .faults import RegisterFault, force_counts, freeze, nack, parse_fault, stop
from .field import EarthFieldModel, RecordedField
from .hmc5883l import Hmc5883lEmulator
from .qmc5883l import Qmc5883lEmulator

EMULATORS = {"hmc5883l": Hmc5883lEmulator, "qmc5883l": Qmc5883lEmulator}

__all__ = [
    "EMULATORS",
    "EarthFieldModel",
    "EmulatedBus",
    "EmulatedDevice",
    "Hmc5883lEmulator",
    "Qmc5883lEmulator",
    "RecordedField",
    "RegisterFault",
    "VirtualClock",
    "fail_between",
    "fail_transactions",
    "force_counts",
    "freeze",
    "nack",
    "parse_fault",
    "stop",
]
