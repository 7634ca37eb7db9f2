"""The command-line contracts, run as a user runs them (a subprocess of the real CLI)."""

from __future__ import annotations

import datetime as dt
import json
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import serial

from firmware_bridge.compass.emulator import EarthFieldModel
from firmware_bridge.compass.recording import CountsRecording, save_counts_csv
from firmware_bridge.nmea.fix import GpsFix
from firmware_bridge.nmea.reader import NmeaReader, read_nmea_file
from firmware_bridge.nmea_out.emitter import NmeaEmitter
from firmware_bridge.nmea_out.sinks import PtySink
from nmea_oracle import plain_checksum_counts

DATA = Path(__file__).parent / "data" / "nmea"
PNG = b"\x89PNG\r\n\x1a\n"


def edge(*args, timeout=60):
    return subprocess.run([sys.executable, "-m", "edge_cli.main", *map(str, args)],
                          capture_output=True, text=True, timeout=timeout)


def test_nmea_inspect_json_lines():
    files = [DATA / "koganei-walk.nmea", DATA / "koganei-walk-damaged.nmea"]
    result = edge("nmea", "inspect", *files, "--json")
    assert result.returncode == 0, result.stderr
    rows = [json.loads(line) for line in result.stdout.splitlines()]
    assert [r["file"] for r in rows] == [str(f) for f in files]
    for row, path in zip(rows, files):
        for key in ("sentences", "valid", "bad_checksum", "by_type", "fixes", "epochs", "rejected"):
            assert key in row
        plain = plain_checksum_counts(path.read_bytes())
        assert row["by_type"]["GGA"] == plain["GGA"] and row["by_type"]["RMC"] == plain["RMC"]
        assert row["bad_checksum"] == row["rejected"].get("bad_checksum", 0)
    assert rows[0]["rejected"] == {} and rows[1]["rejected"]["truncated"] > 0


def test_nmea_inspect_table_and_missing_file():
    result = edge("nmea", "inspect", DATA / "koganei-walk.nmea")
    assert "sentences 1080" in result.stdout and "by type" in result.stdout
    result = edge("nmea", "inspect", "/nonexistent.nmea", "--json")
    assert result.returncode == 2 and "error" in json.loads(result.stdout)


def test_calibrate_then_replay_a_compass(tmp_path):
    model = EarthFieldModel(lambda t: (37 * t) % 360, hard_iron_ga=(0.06, -0.1, 0.03),
                            soft_iron=np.diag([1.08, 0.94, 1.0]), noise_ga=0.001, seed=4)
    rng = np.random.default_rng(4)
    directions = rng.normal(size=(2500, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    sphere = (directions * 0.46) @ model.soft_iron.T + model.hard_iron
    save_counts_csv(tmp_path / "sphere.csv",
                    CountsRecording(np.arange(2500) / 75, np.rint(sphere * 1090).astype(int), 1090.0))
    t = np.arange(0, 20, 1 / 75)
    turn = np.array([model.field_at(x) for x in t])
    save_counts_csv(tmp_path / "turn.csv", CountsRecording(t, np.rint(turn * 1090).astype(int), 1090.0))

    cal = tmp_path / "calib" / "compass.json"
    result = edge("calibrate", "compass", tmp_path / "sphere.csv", "--out", cal, "--plot", tmp_path / "cal.png")
    assert result.returncode == 0, result.stderr
    assert json.loads(cal.read_text())["method"] == "ellipsoid"
    assert (tmp_path / "cal.png").read_bytes()[:8] == PNG

    for chip in ("hmc5883l", "qmc5883l"):
        out = tmp_path / f"{chip}.csv"
        result = edge("compass", "replay", tmp_path / "turn.csv", "--chip", chip, "--calib", cal,
                      "--declination", "-7.6", "--json", "--csv", out, "--plot", tmp_path / f"{chip}.png")
        assert result.returncode == 0, result.stderr
        s = json.loads(result.stdout)
        for key in ("samples", "heading_start_deg", "heading_end_deg", "unwrapped_change_deg", "heading_std_deg"):
            assert key in s
        assert abs(s["unwrapped_change_deg"] - 37 * 20) < 5  # 37 deg/s for 20 s, calibrated
        assert s["samples"] >= 20 * 74 and s["calibrated"] and s["health"]["state"] == "ok"
        assert len(out.read_text().splitlines()) == s["samples"] + 1
        assert (tmp_path / f"{chip}.png").read_bytes()[:8] == PNG


def test_nmea_replay_re_emits_a_recording_on_a_pty(tmp_path):
    link = tmp_path / "gps"
    proc = subprocess.Popen([sys.executable, "-m", "edge_cli.main", "nmea", "replay",
                             DATA / "koganei-walk.nmea", "--pty", link, "--speed", "20"],
                            stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 10
    while not link.is_symlink():
        assert time.monotonic() < deadline and proc.poll() is None
        time.sleep(0.02)
    data = b""
    with serial.Serial(str(link), 9600, timeout=0.5) as port:
        while True:
            try:
                data += port.read(port.in_waiting or 1)  # pyserial drops a partial read on EIO
            except serial.SerialException:  # the replay ended and closed its pseudo-terminal
                break
    assert proc.wait(10) == 0, proc.stderr.read()
    reader = NmeaReader()
    reader.feed(data)
    reader.flush()
    got = reader.take_fixes()
    recorded = read_nmea_file(DATA / "koganei-walk.nmea").fixes
    # Epochs sent before the port opened are flushed by the open (pyserial resets the
    # input); after that every epoch arrives, in order, at its recorded position, the
    # last ones included (the pseudo-terminal drains before it closes).
    position = lambda f: (round(f.lat_deg, 7), round(f.lon_deg, 7))  # noqa: E731
    tail = len(recorded) - 30
    assert [position(f) for f in got[-tail:]] == [position(f) for f in recorded[-tail:]]


def test_gps_read_prints_fixes_as_json(tmp_path):
    sink = PtySink(tmp_path / "gps")
    emitter = NmeaEmitter([sink], rate_hz=5)
    stop = threading.Event()
    fix = GpsFix(lat_deg=35.71, lon_deg=139.52, alt_msl_m=50, quality=1, satellites=8, hdop=1.0)
    thread = threading.Thread(target=emitter.run, args=(lambda utc: GpsFix(**{**fix.__dict__, "utc": utc}), stop),
                              daemon=True)
    thread.start()
    try:
        result = edge("gps", "read", "--port", tmp_path / "gps", "--count", "3", "--json", timeout=30)
    finally:
        stop.set()
        thread.join(5)
        emitter.close()
    assert result.returncode == 0, result.stderr
    rows = [json.loads(line) for line in result.stdout.splitlines()]
    assert len(rows) == 3 and all(r["lat_deg"] == 35.71 and r["has_fix"] for r in rows)
    times = [dt.datetime.fromisoformat(r["utc"]) for r in rows]
    assert times == sorted(times)


@pytest.mark.timeout(400)
def test_demo_runs_end_to_end(tmp_path):
    # the map step (a survey of minutes) is tested by tests/test_map.py on a short drive
    result = edge("demo", "--out", tmp_path / "demo", "--session-s", "20", "--no-map", "--detector",
                  "--detector-images", "16", timeout=380)
    assert result.returncode == 0, result.stdout + result.stderr
    report = json.loads((tmp_path / "demo" / "demo.json").read_text())
    replay = report["replay"]
    assert replay["fused"]["position_error_m"]["mean"] < replay["gps"]["position_error_m"]["mean"]
    assert "fused" in result.stdout and "GPS alone" in result.stdout
    for name in ("replay-map.png", "replay-error.png", "replay-cdf.png", "urban-canyon-out.mcap"):
        assert (tmp_path / "demo" / name).is_file()
    assert report["gps"]["received"] >= report["gps"]["sent"] * 0.95
    assert report["gps"]["max_position_difference_m"] < 0.01
    assert list((tmp_path / "demo").glob("*.png"))
