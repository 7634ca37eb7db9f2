"""``edge replay`` on a simulated session, through the shipped models on their own street
(``--map ''``: the street methods, the detector and the landmarks, which the default map's
structure alone does not run; the default map is the demo's, tests/test_cli.py): the report's
numbers, its plots, and an output session that Foxglove can open."""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import pytest

from edge.session import format as fmt
from edge.session.reader import SessionReader
from edge_cli.main import main
from sim.session import generate_session

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def replayed(tmp_path_factory):
    work = tmp_path_factory.mktemp("replay")
    session = work / "canyon.mcap"
    summary = generate_session(session, "urban-canyon", 24.0, seed=21, progress=None)
    out = work / "out.mcap"
    stdout = io.StringIO()
    with contextlib.redirect_stdout(stdout):          # the command in-process: no process boundary tested
        rc = main(["replay", str(session), "--models", str(ROOT / "models"), "--map", "", "--fast", "--out", str(out),
                   "--report", str(work / "report"), "--json", "--quiet"])
    assert rc == 0
    return json.loads(stdout.getvalue()), work, summary


def test_the_report_compares_gps_vision_and_fused_with_the_truth(replayed):
    report, _, summary = replayed
    for track in [report["fused"], report["gps"], *report["vision"].values()]:
        for key in ("position_error_m", "heading_error_deg"):
            assert set(track[key]) >= {"mean", "median", "p95", "max"}
    assert set(report["vision"]) >= {"edge", "place", "edge_cnn", "landmarks"}
    assert report["fused_vision_method"] == "landmarks"
    assert report["nis"]["compass"]["dof"] == 1 and report["nis"]["gps"]["dof"] == 2
    assert set(report["degradation"]) >= {"detected", "missed", "false_alarms", "mean_delay_s"}
    assert report["degradation"]["spans"] == len([s for s in summary["labels"] if s["sensor"] == "gps"])
    assert report["realtime_factor"] > 0 and report["frames"]["camera"] == 240
    # the filter beats the receiver it distrusts
    assert report["fused"]["position_error_m"]["mean"] < report["gps"]["position_error_m"]["mean"]
    assert report["fused"]["heading_error_deg"]["mean"] < 5.0
    assert sum(report["time_in_state_s"]["gps"].values()) == pytest.approx(24.0, abs=0.5)
    assert report["latency_ms"]["stages"]["detector"]["frames"] == report["frames"]["processed"]
    assert report["latency_ms"]["mode"] == "modelled"
    assert report["latency_measured_ms"]["detector"]["frames"] == report["frames"]["processed"]
    # visual odometry on every frame pair, its scale the session's own camera height
    odo = report["odometry"]
    assert odo["on"] and odo["camera_height_m"] == summary_height(replayed)
    assert odo["steps"] >= 200, odo               # of 239 pairs, at dusk: some frames too dark to track
    assert report["counts"]["loop"]["odometry_steps"] == odo["steps"]
    assert odo["speed_error_mps"]["rms"] < 0.15 and abs(odo["speed_error_mps"]["bias"]) < 0.05
    assert 0.5 < odo["speed_error_mps"]["rms_over_sigma"] < 2.0        # its stated sigma is honest


def summary_height(replayed) -> float:
    _, work, _ = replayed
    return SessionReader(work / "canyon.mcap").metadata["camera_height_m"]


@pytest.mark.timeout(300)
def test_two_replays_of_one_session_give_the_same_report(replayed):
    """Modelled vision latency: two replays of a session, each in a fresh process, give the same
    report byte for byte, whatever the machine's load, apart from the wall times (:data:`WALL_KEYS`).
    (Within one process a second replay can differ: library state such as OpenCV's random
    generator carries over between replays; the product replays once per process.)"""
    import subprocess
    import sys

    from edge_tools.replay_report import without_wall_times

    _, work, _ = replayed
    reports = []
    for _ in range(2):
        r = subprocess.run([sys.executable, "-m", "edge_cli.main", "replay", str(work / "canyon.mcap"), "--models",
                            str(ROOT / "models"), "--fast", "--json", "--quiet"], capture_output=True, text=True,
                           timeout=300, cwd=ROOT)
        assert r.returncode == 0, r.stderr
        reports.append(json.dumps(without_wall_times(json.loads(r.stdout)), sort_keys=True))
    assert reports[0] == reports[1]


def test_the_plots_and_the_json_are_written(replayed):
    _, work, _ = replayed
    for name in ("replay-map.png", "replay-error.png", "replay-cdf.png", "replay.json"):
        path = work / "report" / name
        assert path.is_file() and path.stat().st_size > 1000


def test_the_output_session_shows_why(replayed):
    report, work, _ = replayed
    reader = SessionReader(work / "out.mcap")
    channels = reader.info()["channels"]
    for topic in (fmt.TOPIC_FUSED_FIX, fmt.TOPIC_STATUS, fmt.TOPIC_DETECTIONS, fmt.TOPIC_IMAGE, fmt.TOPIC_NMEA_OUT,
                  fmt.TOPIC_GPS_INPUT, fmt.TOPIC_VISION_PREFIX + "edge", fmt.TOPIC_VISION_PREFIX + "landmarks"):
        assert topic in channels, topic
    assert channels[fmt.TOPIC_DETECTIONS]["messages"] == report["frames"]["processed"]
    health = [m.data for m in reader.messages([fmt.TOPIC_HEALTH])]
    assert len(health) == len(report["health_events"]) and all(h["reason"] for h in health)
    fix = next(reader.messages([fmt.TOPIC_FUSED_FIX])).data
    assert fix.position_covariance_type == fix.PositionCovarianceType.KNOWN and 35.6 < fix.latitude < 35.8
    ann = next(m.data for m in reader.messages([fmt.TOPIC_DETECTIONS]) if m.data.points)
    assert len(ann.points[0].points) == 4 and ann.texts[0].text
    from firmware_bridge.nmea.reader import NmeaReader

    nmea = NmeaReader()
    for m in reader.messages([fmt.TOPIC_NMEA_OUT]):
        nmea.feed(m.data["bytes"])
    nmea.flush()
    fixes = [f for f in nmea.take_fixes() if f.has_fix]
    # the default sentences: heading (HDT) and HDOP (GGA), no GST (it breaks gpsd 3.22 beside HDT)
    assert len(fixes) > 50 and all(f.heading_deg is not None and f.hdop is not None for f in fixes)
    assert all(f.semi_major_m is None for f in fixes)


def test_a_session_states_its_intrinsics_or_none():
    """An imported clip names its camera without intrinsics: none are taken from it (replay then uses
    the vision suite's, as vision does; tests/test_real_clip.py replays such a clip whole)."""
    from edge.intrinsics import stated_intrinsics

    assert stated_intrinsics({"camera": {"width": 320, "height": 240, "note": "GoPro; intrinsics unknown"}}) is None
    assert stated_intrinsics({}) is None
    cam = stated_intrinsics({"camera": {"width": 320, "height": 240, "fx": 228.5, "fy": 228.5, "cx": 160.0,
                                         "cy": 120.0}})
    assert cam is not None and cam.fx == 228.5 and cam.width == 320
