"""A tilting wheelchair with and without an MPU-6050 beside its compass, simulated and replayed:
the session records the accelerometer, replay runs it through its emulator and the real driver,
the loop compensates every compass reading, and the heading is better for it (the same drive,
path, GPS and compass noise; only the accelerometer added)."""

from __future__ import annotations

import math

import pytest

from edge.loop.replay import replay_session
from edge.session import format as fmt
from edge.session.channels import accel_recording
from edge.session.reader import SessionReader
from edge_tools.replay_report import build_report
from sim.profiles import load_compass_profile
from sim.session import generate_session


@pytest.fixture(scope="module")
def drives(tmp_path_factory):
    out = {}
    for name in ("compass-deck", "compass-deck-imu"):
        path = tmp_path_factory.mktemp(name) / "clear.mcap"
        generate_session(path, "clear", 60.0, seed=905, camera=False, progress=None,
                         compass_profile=load_compass_profile(name))
        run = replay_session(path, progress=False, camera=False)
        out[name] = (path, run, build_report(run))
    return out


def test_the_session_records_the_accelerometer_at_100_hz(drives):
    path, _, _ = drives["compass-deck-imu"]
    t_ns, counts, config = accel_recording(SessionReader(path))
    assert config["chip"] == "mpu6050" and config["lsb_per_g"] == 16384.0
    assert len(t_ns) == pytest.approx(6000, abs=2)
    assert abs(counts[:, 2].mean() / 16384.0 - 1.0) < 0.01          # about 1 g up, the platform tilting
    assert accel_recording(SessionReader(drives["compass-deck"][0])) is None
    assert SessionReader(path).info()["channels"][fmt.TOPIC_ACCEL]["rate_hz"] == pytest.approx(100.0, rel=1e-3)


def test_every_reading_is_compensated_and_the_heading_is_better(drives):
    _, run, imu = drives["compass-deck-imu"]
    _, base_run, level = drives["compass-deck"]
    samples = base_run.loop.counts["compass_tilt_compensated"], run.loop.counts["compass_tilt_compensated"]
    assert samples[0] == 0 and samples[1] >= 0.98 * 60 * 15            # the deck compass runs at 15 Hz
    with_imu, without = imu["fused"]["heading_error_deg"], level["fused"]["heading_error_deg"]
    assert with_imu["median"] < 0.6 * without["median"], (with_imu, without)
    assert with_imu["mean"] < without["mean"]
    assert math.isfinite(with_imu["p95"])
