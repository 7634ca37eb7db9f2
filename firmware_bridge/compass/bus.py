"""The I2C bus as the drivers see it: the part of ``smbus2.SMBus`` they use.

On the robot this is ``smbus2.SMBus(n)`` on ``/dev/i2c-n``; in tests and replay it is
``firmware_bridge.compass.emulator.EmulatedBus``, which implements the same methods at
the register level. Either raises ``OSError`` on a bus error (NACK, arbitration lost,
timeout), as the kernel's i2c-dev does.
"""

from __future__ import annotations

from typing import Protocol


class SMBusLike(Protocol):
    def read_byte_data(self, i2c_addr: int, register: int) -> int: ...

    def write_byte_data(self, i2c_addr: int, register: int, value: int) -> None: ...

    def read_i2c_block_data(self, i2c_addr: int, register: int, length: int) -> list[int]: ...


def open_bus(bus_number: int):
    """Open ``/dev/i2c-<bus_number>`` with smbus2 (imported here: only real hardware
    needs it)."""
    from smbus2 import SMBus

    return SMBus(bus_number)
