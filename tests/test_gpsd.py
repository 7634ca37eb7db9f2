"""The real gpsd reads ``edge nmea serve`` through a pseudo-terminal, as a robot's would."""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import time

import pytest

from conftest import require_tools

LAT, LON, SPEED, TRACK = 35.7101234, 139.5212345, 1.2, 87.5


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.gpsd
def test_gpsd_reports_a_3d_fix_with_our_position_speed_and_track(tmp_path):
    require_tools("gpsd", "gpspipe")
    link = tmp_path / "edge-gps"
    serve = subprocess.Popen(
        [sys.executable, "-m", "edge_cli.main", "nmea", "serve", "--pty", str(link),
         "--lat", str(LAT), "--lon", str(LON), "--alt", "55", "--speed", str(SPEED),
         "--heading", str(TRACK), "--rate", "2", "--talker", "GP", "--sigma", "2.5"],
        stderr=subprocess.PIPE, text=True,
    )
    gpsd = None
    try:
        deadline = time.monotonic() + 10
        while not link.is_symlink():
            assert serve.poll() is None, serve.stderr.read()
            assert time.monotonic() < deadline, "no pty link"
            time.sleep(0.05)
        port = free_port()
        gpsd = subprocess.Popen(["gpsd", "-N", "-n", "-b", "-S", str(port), str(link)],
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        tpv = None
        deadline = time.monotonic() + 30
        while tpv is None and time.monotonic() < deadline:
            try:
                out = subprocess.run(["gpspipe", "-w", "-n", "12", f"localhost:{port}"],
                                     capture_output=True, text=True, timeout=10).stdout
            except subprocess.TimeoutExpired:
                continue
            for line in out.splitlines():
                try:
                    msg = json.loads(line)
                except json.JSONDecodeError:  # gpspipe -n may cut its last line
                    continue
                if msg.get("class") == "TPV" and msg.get("mode") == 3:
                    tpv = msg
            if tpv is None:
                time.sleep(0.5)
        assert tpv is not None, "gpsd never reported a 3-D fix"
        assert abs(tpv["lat"] - LAT) < 1e-6 and abs(tpv["lon"] - LON) < 1e-6
        assert tpv["speed"] == pytest.approx(SPEED, abs=0.01)
        assert tpv["track"] == pytest.approx(TRACK, abs=0.01)
        assert tpv["device"] == str(link)
    finally:
        if gpsd is not None:
            gpsd.terminate()
            gpsd.wait(10)
        serve.send_signal(signal.SIGTERM)
        code = serve.wait(10)
    assert code == 0
    assert not link.exists()


@pytest.mark.gpsd
def test_gpsd_gets_a_fix_from_a_simulated_sessions_nmea(tmp_path):
    require_tools("gpsd", "gpspipe")
    import os

    from edge.session.channels import nmea_chunks
    from edge.session.reader import SessionReader
    from firmware_bridge.nmea_out.sinks import PtySink
    from sim.session import generate_session

    generate_session(tmp_path / "s.mcap", "clear", 20.0, seed=1, progress=None, camera=False)
    chunks = nmea_chunks(SessionReader(tmp_path / "s.mcap"))
    link = tmp_path / "gps"
    sink = PtySink(link)
    port = free_port()
    gpsd = subprocess.Popen(["gpsd", "-N", "-n", "-b", "-S", str(port), str(link)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        time.sleep(1.0)
        pipe = subprocess.Popen(["gpspipe", "-w", "-n", "12", f"localhost:{port}"], stdout=subprocess.PIPE, text=True)
        start = time.monotonic()
        for t, data in chunks:  # replayed at 4x
            delay = start + t / 4 - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            os.write(sink._master, data)
        try:
            out, _ = pipe.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            pipe.kill()
            out, _ = pipe.communicate()
    finally:
        gpsd.terminate()
        gpsd.wait(10)
        sink.close()
    tpv = [json.loads(line) for line in out.splitlines() if '"TPV"' in line and line.endswith("}")]
    fixed = [m for m in tpv if m.get("mode", 0) >= 2]
    assert fixed, out[-2000:]
    assert abs(fixed[-1]["lat"] - 35.71) < 0.003 and abs(fixed[-1]["lon"] - 139.523) < 0.004
