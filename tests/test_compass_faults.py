"""Compass faults (issue 14, items 3 and 5): register-level chip faults through the real
drivers (frozen registers, a stopped chip, impossible counts, a chip that stops answering), and
bad counts CSVs through ``edge calibrate compass`` and ``edge compass replay``."""

from __future__ import annotations

import errno
import subprocess
import sys

import numpy as np
import pytest

from edge.compass.replay import replay_recording
from edge_tools.faults.compass import fuzz
from firmware_bridge.compass import Hmc5883l, Qmc5883l
from firmware_bridge.compass.driver import FROZEN_AFTER
from firmware_bridge.compass.emulator import (
    EarthFieldModel,
    EmulatedBus,
    Hmc5883lEmulator,
    Qmc5883lEmulator,
    VirtualClock,
    force_counts,
    freeze,
    nack,
    parse_fault,
    stop,
)
from firmware_bridge.compass.recording import CountsRecording, RecordingError, load_counts_csv, save_counts_csv
from tests.test_compass_driver import read_for

TURNING = EarthFieldModel(lambda t: (20.0 * t) % 360.0, noise_ga=0.001, seed=3)


def rig(chip="hmc5883l", faults=()):
    clock = VirtualClock()
    emulator = (Hmc5883lEmulator if chip == "hmc5883l" else Qmc5883lEmulator)(TURNING, clock.now(), faults=faults)
    bus = EmulatedBus([emulator], clock)
    driver = (Hmc5883l if chip == "hmc5883l" else Qmc5883l)(bus, clock=clock, sleep=clock.sleep)
    assert driver.start()
    return driver, clock


def recording_1531() -> CountsRecording:
    """The issue's frozen run: 1,531 samples at 75 Hz, of which the last 1,149 froze."""
    t = np.arange(1531) / 75.0
    counts = np.rint(np.array([TURNING.field_at(x) for x in t]) * 1090).astype(int)
    return CountsRecording(t, counts, 1090.0)


@pytest.mark.parametrize("chip", ["hmc5883l", "qmc5883l"])
def test_frozen_registers_are_flagged_after_20_identical_samples_and_recovery_follows(chip):
    driver, clock = rig(chip, faults=(freeze(1.0, 2.0),))
    before = read_for(driver, clock, 1.0)
    assert driver.health.state == "ok" and driver.health.frozen_samples == 0 and len(before) > 40
    during = read_for(driver, clock, 0.95)
    held = [r for r in during if r.t > 1.02]
    assert len({r.counts for r in held}) == 1           # the last measurement before the freeze, held
    assert driver.health.state == "frozen" and "identical" in driver.health.last_error
    assert len(held) - FROZEN_AFTER <= driver.health.frozen_samples <= len(held)
    read_for(driver, clock, 0.5)
    assert driver.health.state == "ok"


def test_the_issues_1149_of_1531_frozen_samples_are_flagged_in_the_replay():
    rec = recording_1531()
    s = replay_recording(rec, "hmc5883l", chip_faults=(freeze(rec.t_s[1531 - 1149]),)).summary()
    assert s["health"]["state"] == "frozen"
    assert 1149 - FROZEN_AFTER - 5 <= s["frozen_samples"] <= 1149 and s["refused"] == {}
    clean = replay_recording(rec, "hmc5883l").summary()
    assert clean["health"]["state"] == "ok" and clean["frozen_samples"] == 0


def test_a_real_chip_is_never_flagged_frozen(compass_dir):
    """The recording whose raw triples repeat most often (3.6 % of consecutive pairs)."""
    path = compass_dir / "set-2__unmoved-with-z-pointing-front-and-x-up.csv"
    raw = load_counts_csv(path).counts
    same = np.all(raw[1:] == raw[:-1], axis=1)
    assert 0.02 < same.mean() < 0.05
    s = replay_recording(path, "hmc5883l").summary()
    assert s["health"]["state"] == "ok" and s["frozen_samples"] == 0 and s["refused"] == {}


@pytest.mark.parametrize("chip,forced,problem", [
    ("hmc5883l", force_counts(x=32767, t0=0.5), "x = 32767, outside the HMC5883L's -2048..2047"),
    ("hmc5883l", force_counts(z=-4096, t0=0.5), "z overflow (-4096)"),
    ("qmc5883l", force_counts(y=32767, t0=0.5), "y = 32767: saturated at the int16 limit"),
])
def test_impossible_counts_are_refused_counted_and_flagged(chip, forced, problem):
    driver, clock = rig(chip, faults=(forced,))
    readings = read_for(driver, clock, 1.0)
    good, bad = [r for r in readings if r.t < 0.49], [r for r in readings if r.t > 0.52]
    assert good and not any(r.overflow for r in good)
    assert bad and all(r.overflow and r.problem == problem for r in bad)
    bad = [r for r in readings if r.overflow]
    assert driver.health.state == "invalid" and driver.health.refused_samples == len(bad)
    assert problem in driver.health.last_error


def test_the_replay_leaves_refused_samples_out_and_counts_them():
    rec = recording_1531()
    s = replay_recording(rec, "hmc5883l", chip_faults=(force_counts(x=32767, t0=10.0, t1=12.0),)).summary()
    n = s["refused"]["x = 32767, outside the HMC5883L's -2048..2047"]
    assert 148 <= n <= 151 and s["overflow_samples"] == n
    assert s["samples"] + n >= 1525 and s["health"]["state"] == "ok"      # good again after 12 s


def test_a_stopped_or_silent_chip_gives_no_fresh_samples():
    driver, clock = rig("hmc5883l", faults=(stop(0.5),))    # RDY stays set: the old data, again
    read_for(driver, clock, 1.0)
    assert driver.health.state == "frozen"
    driver, clock = rig("qmc5883l", faults=(stop(0.5),))    # DRDY never comes
    late = [r for r in read_for(driver, clock, 1.5) if r.t > 0.55]
    assert not late and driver.health.state in ("failed", "offline")
    driver, clock = rig("hmc5883l", faults=(nack(0.5),))
    late = [r for r in read_for(driver, clock, 1.5) if r.t > 0.5]
    assert not late and driver.health.state == "offline" and "does not answer" in driver.health.last_error
    with pytest.raises(OSError) as err:
        driver.bus.read_byte_data(0x1E, 0x0A)
    assert err.value.errno == errno.EREMOTEIO


def test_fault_specs_parse_and_bad_ones_are_refused():
    assert parse_fault("freeze@15", t_offset=100.0) == freeze(115.0)
    assert parse_fault("counts@5-6:x=32767") == force_counts(x=32767, t0=5.0, t1=6.0)
    for bad in ("melt@1", "freeze", "freeze@x", "freeze@5-2", "counts@1", "stop@1:x=3", "counts@1:w=2"):
        with pytest.raises(ValueError):
            parse_fault(bad)


# -- the counts CSV ------------------------------------------------------------------------------

def _csv(tmp_path, name, edit=None, gain="1090") -> str:
    t = np.arange(600) / 75.0
    counts = np.rint(np.array([TURNING.field_at(x) for x in t]) * 1090).astype(int)
    lines = [f"# raw magnetometer counts, gain {gain} LSB/gauss", "t_s,x_counts,y_counts,z_counts"]
    lines += [f"{a:.6f},{x},{y},{z}" for a, (x, y, z) in zip(t, counts)]
    if edit:
        edit(lines)
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n")
    return str(path)


def _set(line_no, text):
    def edit(lines):
        lines[line_no - 1] = text
    return edit


BAD_CSV = {   # case: (edit, gain, what the one-line error says)
    "short-row": (_set(103, "1.333333,12,13"), "1090", ":103: 3 fields where the header has 4"),
    "inf-time": (_set(602, "inf,1,2,3"), "1090", ":602: t_s 'inf' is not a finite time"),
    "nan-time": (_set(53, "nan,1,2,3"), "1090", ":53: t_s 'nan' is not a finite time"),
    "counts-1e30": (_set(53, "0.666667,1e30,2,3"), "1090", ":53: x_counts '1e30' is not a whole number"),
    "counts-10^30": (_set(53, "0.666667," + "1" + "0" * 30 + ",2,3"), "1090", ":53: x_counts 1000"),
    "gain-0": (None, "0", ":1: gain 0.0 LSB/gauss is not one of"),
}


@pytest.mark.slow
@pytest.mark.parametrize("command", [["calibrate", "compass"], ["compass", "replay"]])
@pytest.mark.parametrize("case", sorted(BAD_CSV))
def test_a_bad_counts_csv_is_refused_with_file_and_line_and_exit_2(tmp_path, case, command):
    edit, gain, said = BAD_CSV[case]
    path = _csv(tmp_path, f"{case}.csv", edit, gain)
    extra = ["--out", str(tmp_path / "cal.json")] if command[0] == "calibrate" else []
    r = subprocess.run([sys.executable, "-m", "edge_cli.main", *command, path, *extra], capture_output=True,
                       text=True, timeout=30)                  # a timestamp of inf must not run forever
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert f"{path}{said}" in r.stderr, r.stderr
    assert not (tmp_path / "cal.json").exists()


def test_a_gain_argument_no_chip_has_is_refused(tmp_path):
    path = _csv(tmp_path, "good.csv")
    assert len(load_counts_csv(path)) == 600
    for gain in (0.0, -1090.0, float("nan"), 1091.0):
        with pytest.raises(RecordingError, match="is not one of"):
            load_counts_csv(path, gain)
    for edit, said in ((_set(300, "1.0,1,2,3"), ":300: time goes backwards"),
                       (_set(602, "30.0,1,2,3"), ":602: a gap of"),
                       (_set(40, "0.5,2048,2,3"), ":40: x_counts 2048 is outside")):
        with pytest.raises(RecordingError, match=said):
            load_counts_csv(_csv(tmp_path, "bad.csv", edit))
    (tmp_path / "junk.csv").write_bytes(b"t_s,x_counts,y_counts,z_counts\n0.1,1,2,\xff\xfe\n")
    with pytest.raises(RecordingError, match=":2: not text"):
        load_counts_csv(tmp_path / "junk.csv")


@pytest.mark.slow
def test_overflow_rows_in_a_csv_are_replayed_refused_and_said(tmp_path):
    def overflow(lines):
        for k in range(200, 260):
            t, x, y, z = lines[k].split(",")
            lines[k] = f"{t},-4096,{y},{z}"
    path = _csv(tmp_path, "overflow.csv", overflow)
    save_counts_csv(tmp_path / "copy.csv", load_counts_csv(path))          # the -4096 code is kept
    r = subprocess.run([sys.executable, "-m", "edge_cli.main", "compass", "replay", path], capture_output=True,
                       text=True, timeout=30)
    assert r.returncode == 0 and "Traceback" not in r.stderr
    assert "samples refused by the driver: x overflow (-4096)" in r.stderr


@pytest.mark.slow              # ten seconds of fuzzing: the whole suite's, not the quick pass's
def test_the_compass_csv_fuzzer_finds_nothing_in_10_s():
    report = fuzz(seed=14, budget_s=10.0)
    assert report.clean, report.examples
    assert report.inputs > 500
