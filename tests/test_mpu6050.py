"""The MPU-6050 driver against its register-level emulator on an emulated I2C bus: identify,
configure, pace, decode; saturated and asleep samples refused; a reset chip brought back."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_bridge.compass.emulator import EmulatedBus, VirtualClock, fail_between
from firmware_bridge.compass.emulator.faults import force_counts
from firmware_bridge.imu import Mpu6050, make_accel_driver
from firmware_bridge.imu.emulator import Mpu6050Emulator, RecordedAccel, StillAccel
from firmware_bridge.imu.mpu6050 import G_MPS2, REG_PWR_MGMT_1, rate_divider


def rig(source, **options):
    clock = VirtualClock(0.0)
    chip = Mpu6050Emulator(source, clock.now(), **{k: options.pop(k) for k in ("who_am_i", "faults") if k in options})
    fault = options.pop("fault", None)
    bus = EmulatedBus([chip], clock, fault=fault)
    driver = Mpu6050(bus, clock=clock, sleep=clock.sleep, **options)
    return driver, chip, clock


def read_n(driver, n):
    out = []
    for _ in range(n * 4):
        r = driver.read()
        if r is not None:
            out.append(r)
        if len(out) == n:
            break
    return out


def test_a_level_chip_at_rest_reads_one_g_up_at_its_rate():
    driver, chip, clock = rig(StillAccel((0, 0, 1)), rate_hz=100.0)
    assert driver.start() and driver.model == "MPU-6050"
    got = read_n(driver, 50)
    assert len(got) == 50 and not any(r.overflow for r in got)
    assert np.allclose(np.mean([r.mps2 for r in got], 0), [0.0, 0.0, G_MPS2], atol=0.015)
    assert np.std([r.mps2 for r in got], 0) == pytest.approx(np.full(3, 0.003 * G_MPS2), rel=0.35)
    assert np.diff([r.t for r in got]) == pytest.approx(np.full(49, 0.01), abs=1e-6)
    assert driver.health.state == "ok"


@settings(max_examples=40, deadline=None)
@given(st.floats(-80, 80), st.floats(-80, 80), st.sampled_from([2.0, 4.0, 8.0, 16.0]))
def test_a_tilted_chip_reads_gravity_in_its_axes_at_any_range(roll, pitch, range_g):
    r, p = math.radians(roll), math.radians(pitch)
    up = np.array([-math.sin(p), math.sin(r) * math.cos(p), math.cos(r) * math.cos(p)])
    driver, _, _ = rig(StillAccel(up, noise_mg=0.0), rate_hz=50.0, range_g=range_g)
    assert driver.start()
    reading = read_n(driver, 1)[0]
    assert np.allclose(reading.mps2, up * G_MPS2, atol=G_MPS2 * range_g / 32768 * 0.6)


def test_a_recording_is_replayed_sample_for_sample():
    t = np.arange(0, 2.0, 0.01)
    mps2 = np.stack([np.sin(t), np.cos(t), np.full_like(t, G_MPS2)], 1)
    driver, _, _ = rig(RecordedAccel(t, mps2), rate_hz=100.0)
    driver.start()
    got = read_n(driver, 150)
    for reading in got:
        i = int(np.searchsorted(t, reading.t, side="right")) - 1
        assert np.allclose(reading.mps2, mps2[i], atol=2 * G_MPS2 / 16384)


def test_saturated_axes_are_refused_and_counted():
    driver, _, _ = rig(StillAccel((0, 0, 1)), faults=(force_counts(x=32767, t0=0.5, t1=0.6),))
    driver.start()
    got = read_n(driver, 100)
    refused = [r for r in got if r.overflow]
    assert 8 <= len(refused) <= 11 and all("saturated" in r.problem for r in refused)
    assert driver.health.refused_samples == len(refused)


def test_a_chip_that_resets_itself_is_found_asleep_and_brought_back():
    driver, chip, clock = rig(StillAccel((0, 0, 1)), fault=fail_between((1.0, 1.5)))
    driver.start()
    assert len(read_n(driver, 50)) == 50
    chip.write(REG_PWR_MGMT_1, 0x80, clock.now())          # a brown-out: reset, asleep
    later = read_n(driver, 300)
    good = [r for r in later if not r.overflow]
    assert good and good[-1].t > 1.5 and np.allclose(good[-1].mps2, [0, 0, G_MPS2], atol=0.1)
    assert driver.health.recoveries >= 1 and driver.health.state == "ok"


def test_the_family_is_identified_and_strangers_refused():
    driver, _, _ = rig(StillAccel(), who_am_i=0x71)
    assert driver.start() and driver.model == "MPU-9250"
    driver, _, _ = rig(StillAccel(), who_am_i=0x12)
    assert not driver.start() and driver.health.state == "absent"


def test_rates_and_ranges_the_chip_cannot_give_are_refused():
    assert rate_divider(100.0) == 9 and rate_divider(1000.0) == 0 and rate_divider(50.0) == 19
    for bad in (75.0, 3.0, 2000.0):
        with pytest.raises(ValueError, match="1000 / \\(1 \\+ n\\)"):
            rate_divider(bad)
    with pytest.raises(ValueError, match="range"):
        make_accel_driver("mpu6050", None, range_g=3.0)
    with pytest.raises(ValueError, match="unknown accelerometer"):
        make_accel_driver("adxl345", None)
