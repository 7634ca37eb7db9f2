"""The real drivers, on emulated chips: configuration, scaling, pacing, bus errors."""

from __future__ import annotations

import numpy as np
import pytest

from firmware_bridge.compass import Hmc5883l, Qmc5883l, probe_compass
from firmware_bridge.compass.emulator import (
    EarthFieldModel,
    EmulatedBus,
    Hmc5883lEmulator,
    Qmc5883lEmulator,
    VirtualClock,
    fail_between,
    fail_transactions,
)


def rig(chip="hmc5883l", field=None, fault=None, **driver_options):
    clock = VirtualClock()
    source = field or EarthFieldModel(lambda t: 30.0 * t)
    emulator = (Hmc5883lEmulator if chip == "hmc5883l" else Qmc5883lEmulator)(source, clock.now())
    bus = EmulatedBus([emulator], clock, fault=fault)
    cls = Hmc5883l if chip == "hmc5883l" else Qmc5883l
    driver = cls(bus, clock=clock, sleep=clock.sleep, **driver_options)
    return driver, emulator, bus, clock, source


def read_for(driver, clock, seconds):
    end = clock.now() + seconds
    out = []
    while clock.now() < end:
        r = driver.read()
        if r is not None:
            out.append(r)
    return out


def test_hmc_configures_the_chip_and_reads_the_field_in_gauss_and_microtesla():
    driver, chip, _, clock, source = rig(samples_averaged=8, rate_hz=75.0)
    assert driver.start() and driver.health.state == "ok"
    assert chip.regs[0] == (3 << 5) | (6 << 2) and chip.regs[1] == 0x20 and chip.regs[2] == 0x00
    readings = read_for(driver, clock, 2.0)
    assert 148 <= len(readings) <= 151
    for r in readings[::10]:  # within a period's turn (0.4 degrees) and a count
        assert np.allclose(r.gauss, source.field_at(r.t), atol=0.005)
        assert np.allclose(r.microtesla, np.asarray(r.gauss) * 100)
    gaps = np.diff([r.t for r in readings])
    assert np.allclose(gaps, 1 / 75, atol=2e-3)
    assert len({r.counts for r in readings}) == len(readings)  # every sample new (heading turns)


def test_hmc_range_selects_the_gain_and_flags_overflow():
    strong = type("F", (), {"t_start": 0, "t_end": 1e9, "field_at": lambda self, t: np.array([3.0, 0.1, -0.2])})()
    driver, chip, _, clock, _ = rig(field=strong, range_ga=4.0)
    driver.start()
    r = driver.read()
    assert driver.lsb_per_gauss == 440 and not r.overflow
    assert r.gauss == pytest.approx((3.0, 0.1, -0.2), abs=1 / 440)
    driver, *_ = rig(field=strong, range_ga=1.3)
    driver.start()
    r = driver.read()
    assert r.overflow and r.problem == "x overflow (-4096)"          # 3 gauss at 1090 LSB/gauss
    assert driver.health.state == "invalid" and driver.health.refused_samples == 1


def test_qmc_polls_data_ready_and_skips_nothing():
    driver, chip, _, clock, source = rig("qmc5883l", rate_hz=100.0, range_ga=8.0)
    assert driver.start()
    assert chip.regs[0x09] == (0 << 6) | (1 << 4) | (2 << 2) | 1 and chip.regs[0x0B] == 0x01
    readings = read_for(driver, clock, 1.0)
    assert 98 <= len(readings) <= 101 and driver.skipped == 0
    assert driver.lsb_per_gauss == 3000
    for r in readings[::10]:
        assert np.allclose(r.gauss, source.field_at(r.t), atol=0.01)


def test_probe_identifies_the_chip_on_the_bus():
    clock = VirtualClock()
    field = EarthFieldModel(lambda t: 0.0)
    for emulators, expected in (
        ([Hmc5883lEmulator(field, 0.0)], Hmc5883l),
        ([Qmc5883lEmulator(field, 0.0)], Qmc5883l),
        ([Qmc5883lEmulator(field, 0.0), Hmc5883lEmulator(field, 0.0)], Hmc5883l),
    ):
        found = probe_compass(EmulatedBus(emulators, clock), clock=clock, sleep=clock.sleep)
        assert type(found) is expected
    assert probe_compass(EmulatedBus([], clock), clock=clock, sleep=clock.sleep) is None


def test_short_error_bursts_are_retried_and_reported_as_degraded():
    driver, _, bus, clock, _ = rig()
    driver.start()
    n = bus.transactions
    bus.fault = fail_transactions((n + 3, 2))  # two failures: within the 3 retries
    readings = read_for(driver, clock, 0.2)
    assert len(readings) >= 14 and driver.health.total_retries == 2
    assert driver.health.total_failures == 0 and driver.health.state == "ok"


@pytest.mark.parametrize("chip", ["hmc5883l", "qmc5883l"])
def test_an_outage_makes_the_driver_unhealthy_and_it_recovers_without_raising(chip):
    driver, emulator, bus, clock, source = rig(chip)
    driver.start()
    read_for(driver, clock, 0.5)
    bus.fault = fail_between((1.0, 2.0))
    states = []
    end = 4.0
    while clock.now() < end:
        r = driver.read()
        states.append((clock.now(), driver.health.state, r))
    during = [s for t, s, r in states if 1.0 < t < 1.95]
    assert "failed" in during and "offline" in during
    assert all(r is None for t, s, r in states if 1.05 < t < 1.95)
    # Back within the driver's longest backoff (1 s) and a few periods of the bus recovering.
    after = [(s, r) for t, s, r in states if t > 2.0 + driver.max_backoff_s + 0.1]
    assert after and all(s == "ok" and r is not None for s, r in after)
    assert driver.health.recoveries >= 1 and driver.health.total_failures >= 5
    assert np.allclose(after[-1][1].gauss, source.field_at(after[-1][1].t), atol=0.02)


def test_a_chip_reset_during_an_outage_is_reconfigured():
    driver, emulator, bus, clock, source = rig()
    driver.start()
    read_for(driver, clock, 0.2)
    bus.fault = fail_between((0.3, 0.8))
    read_for(driver, clock, 0.3)
    bus.devices[0x1E] = Hmc5883lEmulator(source, clock.now())  # power-on defaults: single mode, 15 Hz
    readings = read_for(driver, clock, 1.5)
    assert bus.devices[0x1E].regs[2] == 0x00 and bus.devices[0x1E].regs[0] & 0x1C == 6 << 2
    late = [r for r in readings if r.t > 1.2]
    assert len(late) > 30 and driver.health.state == "ok"


def test_an_absent_chip_is_reported_not_raised():
    clock = VirtualClock()
    driver = Hmc5883l(EmulatedBus([], clock), clock=clock, sleep=clock.sleep)
    assert driver.start() is False and driver.health.state == "absent"
    assert all(driver.read() is None for _ in range(400))
    assert driver.health.state == "absent" and "0x1E" in driver.health.last_error
