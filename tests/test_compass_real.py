"""Real HMC5883L recordings through the emulator, the real driver and the heading pipeline."""

from __future__ import annotations

import numpy as np
import pytest

from edge.angles import unwrap_deg
from edge.compass.calibration import fit_calibration
from edge.compass.replay import replay_recording
from firmware_bridge.compass.recording import load_counts_csv


@pytest.fixture(scope="module")
def set2_calibration(compass_dir):
    return fit_calibration(load_counts_csv(compass_dir / "set-2__full-sphere.csv").gauss)


def raw_turn_deg(path, plane_axes) -> float:
    """Independent of the pipeline: total angle swept by the raw counts around the
    centre of their circle in the given pair of chip axes."""
    c = load_counts_csv(path).counts.astype(float)[:, plane_axes]
    centre = (c.max(axis=0) + c.min(axis=0)) / 2
    a = unwrap_deg(np.degrees(np.arctan2(c[:, 1] - centre[1], c[:, 0] - centre[0])))
    return float(a[-1] - a[0])


def test_full_sphere_calibration(set2_calibration):
    cal = set2_calibration
    assert cal.method == "ellipsoid" and cal.coverage >= 0.9
    assert cal.residual_rms < 0.02 and 45 < cal.field_ga * 100 < 60  # uT, a plausible earth field


def test_a_pan_with_z_up_swings_back_and_forth(compass_dir, set2_calibration):
    replay = replay_recording(compass_dir / "set-2__pan-along-z-pointing-up.csv", "hmc5883l", set2_calibration)
    s = replay.summary()
    assert s["health"]["state"] == "ok" and s["samples"] > 1800
    assert s["swing_deg"] > 30 and abs(s["unwrapped_change_deg"]) < s["swing_deg"]
    smooth = np.convolve(unwrap_deg(replay.heading_mag_deg), np.ones(37) / 37, mode="valid")[::10]
    direction = np.sign(np.diff(smooth))
    direction = direction[direction != 0]
    assert np.count_nonzero(np.diff(direction)) >= 4  # it changes direction repeatedly


def test_an_unmoved_board_holds_its_heading_for_ten_minutes(compass_dir, set2_calibration):
    s = replay_recording(compass_dir / "set-2__unmoved-with-x-pointing-forward-10min.csv", "hmc5883l",
                         set2_calibration).summary()
    assert s["duration_s"] > 600 and s["heading_std_deg"] < 1.0 and abs(s["unwrapped_change_deg"]) < 1.0


def test_a_ccw_rotation_with_x_up_turns_the_heading_down_by_what_the_raw_counts_sweep(
        compass_dir, set2_calibration):
    path = compass_dir / "set-2__rotate-ccw-around-x-pointing-up.csv"
    s = replay_recording(path, "hmc5883l", set2_calibration, orientation="x=up,y=left").summary()
    sweep = raw_turn_deg(path, [1, 2])  # the rotation happens in the chip's y-z plane
    assert s["unwrapped_change_deg"] < -600  # counter-clockwise from above: heading falls
    assert abs(abs(s["unwrapped_change_deg"]) - abs(sweep)) < 15


def test_qmc5883l_emulator_gives_the_same_headings(compass_dir, set2_calibration):
    path = compass_dir / "set-2__pan-along-z-pointing-up.csv"
    hmc = replay_recording(path, "hmc5883l", set2_calibration).summary()
    qmc = replay_recording(path, "qmc5883l", set2_calibration).summary()
    assert abs(hmc["heading_mean_deg"] - qmc["heading_mean_deg"]) < 0.2
    assert abs(hmc["swing_deg"] - qmc["swing_deg"]) < 1.0


def test_set1_needs_its_mounting_orientation(compass_dir):
    sphere = load_counts_csv(compass_dir / "set-1__tilt-sphere.csv").gauss
    path = compass_dir / "set-1__rotate-360ccw-around-z-pointing-up.csv"
    wrong = replay_recording(path, "hmc5883l", fit_calibration(sphere)).summary()
    right = replay_recording(path, "hmc5883l", fit_calibration(sphere, orientation="x=forward,y=up")).summary()
    sweep = raw_turn_deg(path, [0, 2])  # this board turns in the chip's x-z plane: y is up
    assert abs(right["unwrapped_change_deg"]) > 600
    assert abs(abs(right["unwrapped_change_deg"]) - abs(sweep)) < 15
    assert abs(wrong["unwrapped_change_deg"]) < 200  # with z taken as up the turns are missed


def test_every_recording_loads_and_padding_rows_are_dropped(compass_dir):
    for path in sorted(compass_dir.glob("*.csv")):
        rec = load_counts_csv(path)
        assert len(rec) > 1000 and np.all(np.diff(rec.t_s) >= 0), path.name
    padded = load_counts_csv(compass_dir / "set-1__unmoved-z-pointing-left.csv")
    assert any("trailing all-zero rows dropped" in c for c in padded.comments)
    assert not np.any(np.all(padded.counts == 0, axis=1))
