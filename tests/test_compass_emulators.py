"""The chip emulators honour their registers, read through the smbus2-style bus."""

from __future__ import annotations

import errno

import numpy as np
import pytest

from firmware_bridge.compass.emulator import EmulatedBus, Hmc5883lEmulator, Qmc5883lEmulator, VirtualClock


class ConstantField:
    t_start, t_end = 0.0, 1e9

    def __init__(self, gauss):
        self.gauss = np.asarray(gauss, float)

    def field_at(self, t):
        return self.gauss


def hmc(field=(0.2, -0.1, -0.4)):
    clock = VirtualClock()
    chip = Hmc5883lEmulator(ConstantField(field), clock.now())
    return chip, EmulatedBus([chip], clock), clock


def qmc(field=(0.2, -0.1, -0.4)):
    clock = VirtualClock()
    chip = Qmc5883lEmulator(ConstantField(field), clock.now())
    return chip, EmulatedBus([chip], clock), clock


def be16(hi, lo):
    v = (hi << 8) | lo
    return v - 65536 if v & 0x8000 else v


def test_hmc_identification_and_power_on_defaults():
    _, bus, _ = hmc()
    assert bytes(bus.read_i2c_block_data(0x1E, 0x0A, 3)) == b"H43"
    assert [bus.read_byte_data(0x1E, r) for r in (0, 1, 2)] == [0x10, 0x20, 0x01]


def test_hmc_data_are_big_endian_in_x_z_y_order_at_the_gain_in_force():
    _, bus, clock = hmc((0.2, -0.1, -0.4))
    bus.write_byte_data(0x1E, 0x00, 0x18)  # 75 Hz
    bus.write_byte_data(0x1E, 0x02, 0x00)  # continuous
    clock.sleep(0.02)
    raw = bus.read_i2c_block_data(0x1E, 0x03, 6)
    assert (be16(*raw[0:2]), be16(*raw[2:4]), be16(*raw[4:6])) == (218, -436, -109)  # x, z, y at 1090


def test_hmc_gain_change_applies_one_measurement_late_and_overflow_reads_minus_4096():
    _, bus, clock = hmc((0.2, -0.1, -2.0))  # -2180 counts at 1090 LSB/G: beyond -2048
    bus.write_byte_data(0x1E, 0x00, 0x18)
    bus.write_byte_data(0x1E, 0x02, 0x00)
    clock.sleep(0.014)
    assert be16(*bus.read_i2c_block_data(0x1E, 0x05, 2)) == -4096
    bus.read_i2c_block_data(0x1E, 0x03, 6)
    bus.write_byte_data(0x1E, 0x01, 0x40)  # gain 2: +-1.9 G, 820 LSB/G
    clock.sleep(1 / 75)
    raw = bus.read_i2c_block_data(0x1E, 0x03, 6)
    assert be16(*raw[2:4]) == -4096  # the first measurement still used 1090
    clock.sleep(1 / 75)
    raw = bus.read_i2c_block_data(0x1E, 0x03, 6)
    assert be16(*raw[2:4]) == round(-2.0 * 820) and be16(*raw[0:2]) == round(0.2 * 820)


def test_hmc_partial_read_locks_the_output_until_all_six_are_read():
    chip, bus, clock = hmc()
    bus.write_byte_data(0x1E, 0x00, 0x18)
    bus.write_byte_data(0x1E, 0x02, 0x00)
    clock.sleep(0.014)
    bus.read_i2c_block_data(0x1E, 0x03, 2)
    assert bus.read_byte_data(0x1E, 0x09) & 0x02  # LOCK
    clock.sleep(0.1)
    bus.read_byte_data(0x1E, 0x0A)
    assert chip.dropped_while_locked >= 7
    bus.read_i2c_block_data(0x1E, 0x05, 4)
    assert bus.read_byte_data(0x1E, 0x09) & 0x02 == 0


def test_hmc_single_measurement_sets_rdy_then_idles_and_reading_clears_rdy():
    _, bus, clock = hmc()
    bus.write_byte_data(0x1E, 0x02, 0x01)
    assert bus.read_byte_data(0x1E, 0x09) & 0x01 == 0
    clock.sleep(0.007)
    assert bus.read_byte_data(0x1E, 0x09) & 0x01
    assert bus.read_byte_data(0x1E, 0x02) == 0x03  # back to idle
    bus.read_i2c_block_data(0x1E, 0x03, 6)
    assert bus.read_byte_data(0x1E, 0x09) & 0x01 == 0


def test_hmc_register_pointer_auto_increments():
    _, bus, _ = hmc()
    bus.write_byte(0x1E, 0x0A)
    assert bytes(bus.read_byte(0x1E) for _ in range(3)) == b"H43"
    assert bus.read_byte(0x1E) == 0x10  # wrapped from 12 to configuration A


def test_qmc_chip_id_soft_reset_and_standby():
    chip, bus, clock = qmc()
    assert bus.read_byte_data(0x0D, 0x0D) == 0xFF
    bus.write_byte_data(0x0D, 0x09, 0x1D)
    bus.write_byte_data(0x0D, 0x0A, 0x80)  # soft reset: back to standby
    assert bus.read_byte_data(0x0D, 0x09) == 0x00
    clock.sleep(1.0)
    assert chip.measurements == 0


def test_qmc_little_endian_xyz_drdy_cleared_by_reading_and_dor_when_skipped():
    _, bus, clock = qmc((0.2, -0.1, -0.4))
    bus.write_byte_data(0x0D, 0x09, 0x0D | 0x00)  # 512 OSR, 2 G, 200 Hz, continuous
    clock.sleep(0.0051)
    assert bus.read_byte_data(0x0D, 0x06) & 0x01
    raw = bus.read_i2c_block_data(0x0D, 0x00, 6)
    counts = [int.from_bytes(bytes(raw[i:i + 2]), "little", signed=True) for i in (0, 2, 4)]
    assert counts == [2400, -1200, -4800]
    assert bus.read_byte_data(0x0D, 0x06) & 0x01 == 0
    clock.sleep(0.011)  # two measurements, the first never read
    assert bus.read_byte_data(0x0D, 0x06) & 0x05 == 0x05


def test_qmc_saturates_with_ovl_and_holds_data_until_register_5_is_read():
    chip, bus, clock = qmc((3.0, 0.0, 0.0))  # beyond the 2 G range's int16 limit
    bus.write_byte_data(0x0D, 0x09, 0x0D)
    clock.sleep(0.0051)
    assert bus.read_byte_data(0x0D, 0x06) & 0x02
    assert int.from_bytes(bytes(bus.read_i2c_block_data(0x0D, 0x00, 2)), "little", signed=True) == 32767
    clock.sleep(0.02)
    bus.read_byte_data(0x0D, 0x06)  # the emulator catches up at each transaction
    assert chip.held_back >= 3  # reading began at 0x00 and stopped before 0x05
    bus.read_byte_data(0x0D, 0x05)
    clock.sleep(0.0051)
    assert bus.read_byte_data(0x0D, 0x06) & 0x01


def test_qmc_pointer_roll_over():
    _, bus, _ = qmc()
    bus.write_byte_data(0x0D, 0x0A, 0x40)
    bus.write_byte(0x0D, 0x06)
    bus.read_byte(0x0D)
    bus.read_byte(0x0D)
    assert bus.read_i2c_block_data(0x0D, 0x06, 2)[1] == bus.read_byte_data(0x0D, 0x00)


def test_absent_address_and_injected_faults_raise_oserror_like_i2c_dev():
    _, bus, _ = hmc()
    with pytest.raises(OSError) as info:
        bus.read_byte_data(0x0D, 0x0D)
    assert info.value.errno == errno.EREMOTEIO
    bus.fault = lambda n, now: True
    with pytest.raises(OSError):
        bus.read_byte_data(0x1E, 0x0A)
