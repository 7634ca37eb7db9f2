"""The accelerometer beside the compass: the InvenSense MPU-6050 (and its register-compatible
MPU-6500 / MPU-9250 family) on I2C, its driver and a register-level emulator."""

from .mpu6050 import AccelReading, Mpu6050

ACCEL_CHIPS = {"mpu6050": Mpu6050}


def make_accel_driver(chip: str, bus, **options):
    """The driver of ``chip`` on ``bus`` (one of :data:`ACCEL_CHIPS`)."""
    if chip not in ACCEL_CHIPS:
        raise ValueError(f"unknown accelerometer {chip!r}; choose from {sorted(ACCEL_CHIPS)}")
    return ACCEL_CHIPS[chip](bus, **options)


__all__ = ["ACCEL_CHIPS", "AccelReading", "Mpu6050", "make_accel_driver"]
