"""Replay a raw-counts recording through a chip emulator and the real driver.

The recording drives the emulated chip register for register on a virtual clock; the
driver configures the chip, paces its reads and decodes the registers exactly as on the
robot; the heading pipeline (calibration, mounting, declination) turns each sample into
a heading. What comes out is what the robot would have computed: samples the driver refuses
(impossible counts) are left out and counted by reason in ``refused``; samples read while the
registers were frozen are kept, as the driver hands them on, and counted in the health.
``chip_faults`` (:mod:`firmware_bridge.compass.emulator.faults`) inject register-level faults.
"""

from __future__ import annotations

import csv
import os
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from firmware_bridge.compass import make_driver
from firmware_bridge.compass.emulator import EMULATORS, EmulatedBus, RecordedField, VirtualClock
from firmware_bridge.compass.reading import MagReading
from firmware_bridge.compass.recording import CountsRecording, load_counts_csv

from ..angles import circular_mean_deg, circular_std_deg, unwrap_deg
from .calibration import CompassCalibration
from .heading import CompassHeading

REPLAY_RATE_HZ = {"hmc5883l": 75.0, "qmc5883l": 100.0}
"""Default output rates: the recordings' 75 Hz, or the nearest faster QMC5883L rate."""


@dataclass
class CompassReplay:
    file: str
    chip: str
    rate_hz: float
    calibrated: bool
    orientation: str
    declination_deg: float
    readings: list[MagReading]
    heading_mag_deg: np.ndarray
    heading_true_deg: np.ndarray
    health: dict
    emulator: dict = field(default_factory=dict)
    refused: dict = field(default_factory=dict)   # samples the driver refused, by reason

    def summary(self) -> dict:
        heading = self.heading_mag_deg
        n = len(heading)
        out = {
            "file": self.file,
            "chip": self.chip,
            "rate_hz": self.rate_hz,
            "samples": n,
            "overflow_samples": sum(self.refused.values()),      # refused by the driver, left out
            "refused": dict(self.refused),
            "frozen_samples": int(self.health.get("frozen_samples", 0)),   # read while the registers were frozen
            "calibrated": self.calibrated,
            "orientation": self.orientation,
            "declination_deg": self.declination_deg,
            "health": self.health,
            "emulator": self.emulator,
        }
        if n:
            unwrapped = unwrap_deg(heading)
            out.update(
                duration_s=float(self.readings[-1].t - self.readings[0].t),
                heading_start_deg=float(heading[0]),
                heading_end_deg=float(heading[-1]),
                unwrapped_change_deg=float(unwrapped[-1] - unwrapped[0]),
                swing_deg=float(unwrapped.max() - unwrapped.min()),
                heading_mean_deg=circular_mean_deg(heading),
                heading_std_deg=circular_std_deg(heading),
                heading_true_mean_deg=circular_mean_deg(self.heading_true_deg),
                field_mean_ut=float(np.mean([np.linalg.norm(r.microtesla) for r in self.readings])),
            )
        return out

    def write_csv(self, path: str | os.PathLike) -> None:
        with open(path, "w", newline="") as handle:
            writer = csv.writer(handle)
            writer.writerow(["t_s", "x_counts", "y_counts", "z_counts", "x_ut", "y_ut", "z_ut",
                             "heading_mag_deg", "heading_true_deg", "overflow"])
            for r, hm, ht in zip(self.readings, self.heading_mag_deg, self.heading_true_deg):
                ut = r.microtesla
                writer.writerow([f"{r.t:.6f}", *r.counts, *(f"{v:.3f}" for v in ut),
                                 f"{hm:.3f}", f"{ht:.3f}", int(r.overflow)])


def replay_recording(
    path: str | os.PathLike | CountsRecording,
    chip: str = "hmc5883l",
    calibration: CompassCalibration | None = None,
    orientation: str | None = None,
    declination_deg: float = 0.0,
    rate_hz: float | None = None,
    lsb_per_gauss: float | None = None,
    fault=None,
    chip_faults=(),
) -> CompassReplay:
    if chip not in EMULATORS:
        raise ValueError(f"unknown chip {chip!r}; choose from {sorted(EMULATORS)}")
    recording = path if isinstance(path, CountsRecording) else load_counts_csv(path, lsb_per_gauss)
    source = RecordedField(recording)
    clock = VirtualClock(source.t_start)
    emulator = EMULATORS[chip](source, clock.now(), faults=chip_faults)
    bus = EmulatedBus([emulator], clock, fault=fault)
    rate = REPLAY_RATE_HZ[chip] if rate_hz is None else rate_hz
    driver = make_driver(chip, bus, rate_hz=rate, clock=clock, sleep=clock.sleep)
    driver.start()
    readings: list[MagReading] = []
    refused: Counter = Counter()
    health = driver.health.to_json()
    end = source.t_end + 1.0            # a chip that never measures (bus down) ends here, too
    while not emulator.exhausted and clock.now() <= end:
        health = driver.health.to_json()  # the read that runs past the end does not count
        reading = driver.read()
        if emulator.exhausted:
            break
        if reading is not None and reading.overflow:
            refused[reading.problem or "overflow"] += 1
        elif reading is not None:
            readings.append(reading)
    pipeline = CompassHeading(calibration, declination_deg, orientation)
    raw = np.array([r.gauss for r in readings]).reshape(-1, 3)
    magnetic = pipeline.magnetic(raw) if len(raw) else np.zeros(0)
    return CompassReplay(
        file="(recording)" if isinstance(path, CountsRecording) else os.fspath(path),
        chip=chip,
        rate_hz=rate,
        calibrated=calibration is not None,
        orientation=pipeline.calibration.orientation,
        declination_deg=declination_deg,
        readings=readings,
        heading_mag_deg=np.atleast_1d(magnetic),
        heading_true_deg=np.atleast_1d(pipeline.true(raw)) if len(raw) else np.zeros(0),
        health=health,
        refused=dict(refused),
        emulator={
            "measurements": emulator.measurements,
            "bus_transactions": bus.transactions,
            "faults_injected": bus.faults_injected,
            "recorded_samples": len(recording),
        },
    )


def replay_accel(t_s, counts, lsb_per_g: float, rate_hz: float = 100.0, range_g: float = 2.0):
    """Recorded accelerometer counts (``t_s`` (n,) s, ``counts`` (n, 3) chip axes at ``lsb_per_g``)
    through the MPU-6050 emulator and its real driver on a virtual clock: the readings the driver
    hands on (its refusals left out) and its health."""
    from firmware_bridge.imu import Mpu6050
    from firmware_bridge.imu.emulator import Mpu6050Emulator, RecordedAccel
    from firmware_bridge.imu.mpu6050 import G_MPS2

    source = RecordedAccel(t_s, np.asarray(counts, float) / float(lsb_per_g) * G_MPS2)
    clock = VirtualClock(source.t_start)
    chip = Mpu6050Emulator(source, clock.now())
    driver = Mpu6050(EmulatedBus([chip], clock), rate_hz=rate_hz, range_g=range_g, clock=clock, sleep=clock.sleep)
    driver.start()
    readings = []
    end = source.t_end + 1.0
    while not chip.exhausted and clock.now() <= end:
        reading = driver.read()
        if chip.exhausted:
            break
        if reading is not None and not reading.overflow:
            readings.append(reading)
    return readings, driver.health.to_json()
