"""The real gpsd reads ``edge nmea serve`` through a pseudo-terminal, as a robot's would."""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass

import pytest

from conftest import require_tools, skip_or_fail

LAT, LON, SPEED, TRACK = 35.7101234, 139.5212345, 1.2, 87.5


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.gpsd
def test_gpsd_reports_a_3d_fix_with_our_position_speed_and_track(tmp_path):
    require_tools("gpsd", "gpspipe")
    watch = serve_and_watch(tmp_path, ["--lat", str(LAT), "--lon", str(LON), "--alt", "55", "--speed", str(SPEED),
                                       "--heading", str(TRACK), "--rate", "2", "--talker", "GP", "--sigma", "2.5"], 8.0)
    fixed = [m for m in map(json.loads, watch.lines) if m.get("class") == "TPV" and m.get("mode") == 3]
    assert fixed, "gpsd never reported a 3-D fix"
    tpv = fixed[-1]
    assert abs(tpv["lat"] - LAT) < 1e-6 and abs(tpv["lon"] - LON) < 1e-6
    assert tpv["speed"] == pytest.approx(SPEED, abs=0.01)
    assert tpv["track"] == pytest.approx(TRACK, abs=0.01)
    assert tpv["device"] == str(tmp_path / "edge-gps")
    assert watch.serve_code == 0                       # SIGTERM: a clean exit
    assert not (tmp_path / "edge-gps").exists()        # and the link removed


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


# -- issue 14 items 10 and 13: no fix looks like no fix; defaults gpsd and its client survive --------

GPS_CLIENT = """
import sys, gps
s = gps.gps(host="127.0.0.1", port=sys.argv[1], mode=gps.WATCH_ENABLE | gps.WATCH_JSON)
for _ in range(int(sys.argv[2])):
    r = s.next()
    print(r["class"], r.get("mode", ""), flush=True)
"""


def gps_client_python() -> str:
    """A Python with gpsd's own client (Debian: python3-gps); skip, or fail in CI, without one."""
    import shutil

    for python in ("/usr/bin/python3", shutil.which("python3")):
        if python and subprocess.run([python, "-c", "import gps"], capture_output=True).returncode == 0:
            return python
    skip_or_fail("gpsd's Python client (python3-gps) not installed", "GPSD")


def gpsd_version() -> tuple[int, ...]:
    out = subprocess.run(["gpsd", "-V"], capture_output=True, text=True).stdout
    return tuple(int(x) for x in out.split()[1].split("."))


@dataclass
class Watched:
    lines: list[str]                       # gpspipe -w, whole lines
    client: tuple[int, str] | None         # gpsd's Python client: exit code, output
    serve_code: int                        # edge nmea serve's, after SIGTERM


def serve_and_watch(tmp_path, serve_args: list[str], seconds: float, client_reports: int = 0) -> Watched:
    """``edge nmea serve`` (5 Hz unless ``serve_args`` say otherwise) on a pty and the real gpsd
    reading it: gpspipe -w's lines over ``seconds`` and, with ``client_reports``, gpsd's Python
    client reading that many reports."""
    link = tmp_path / "edge-gps"
    serve = subprocess.Popen([sys.executable, "-m", "edge_cli.main", "nmea", "serve", "--pty", str(link),
                              "--rate", "5", "--duration", str(seconds + 4), *serve_args],
                             stderr=subprocess.PIPE, text=True)
    gpsd = client = None
    try:
        deadline = time.monotonic() + 10
        while not link.is_symlink():
            assert serve.poll() is None, serve.stderr.read()
            assert time.monotonic() < deadline, "no pty link"
            time.sleep(0.05)
        port = free_port()
        gpsd = subprocess.Popen(["gpsd", "-N", "-n", "-b", "-S", str(port), str(link)],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(0.5)
        if client_reports:
            client = subprocess.Popen([gps_client_python(), "-c", GPS_CLIENT, str(port), str(client_reports)],
                                      stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        lines = subprocess.run(["timeout", str(seconds), "gpspipe", "-w", f"localhost:{port}"],
                               capture_output=True, text=True).stdout.splitlines()
        result = None
        if client is not None:
            try:
                out, err = client.communicate(timeout=10)
            except subprocess.TimeoutExpired:
                client.kill()
                out, err = client.communicate()
            result = (client.returncode, out + err)
    finally:
        if gpsd is not None:
            gpsd.terminate()
            gpsd.wait(10)
        serve.send_signal(signal.SIGTERM)
        code = serve.wait(10)
    return Watched(lines[:-1], result, code)       # the last line may be cut by the timeout


@pytest.mark.gpsd
def test_quality_0_is_no_fix_to_gpsd(tmp_path):
    """``edge nmea serve --quality 0`` (issue 14 item 10): gpsd reported mode 3 while the stream
    kept a position and 10 satellites; now gpsd sees no fix and no position."""
    require_tools("gpsd", "gpspipe")
    lines = serve_and_watch(tmp_path, ["--lat", str(LAT), "--lon", str(LON), "--alt", "55", "--quality", "0",
                                       "--heading", str(TRACK), "--talker", "GP"], 5.0).lines
    tpv = [json.loads(line) for line in lines if '"class":"TPV"' in line]
    assert len(tpv) >= 10, lines[-5:]
    assert all(m.get("mode", 0) <= 1 and "lat" not in m and "lon" not in m for m in tpv), tpv[-1]


@pytest.mark.gpsd
def test_the_default_sentences_keep_gpsd_and_its_python_client_whole(tmp_path):
    """Issue 14 item 13: the defaults (GGA, RMC, VTG, GSA, HDT) through the real gpsd: every
    report is JSON, ATT carries the heading, TPV a 3-D fix; gpsd's own Python client reads 25
    reports without raising."""
    require_tools("gpsd", "gpspipe")
    watch = serve_and_watch(tmp_path, ["--lat", str(LAT), "--lon", str(LON), "--alt", "55", "--geoid-sep", "36.7",
                                       "--heading", str(TRACK), "--speed", str(SPEED), "--sigma", "2.5"], 5.0,
                            client_reports=25)
    lines, (code, out) = watch.lines, watch.client
    reports = [json.loads(line) for line in lines]              # raises on any invalid line
    att = [m for m in reports if m["class"] == "ATT"]
    assert att and all(m["heading"] == pytest.approx(TRACK) for m in att)
    assert [m for m in reports if m["class"] == "TPV" and m.get("mode") == 3]
    assert not [m for m in reports if m["class"] == "GST"]     # no GST: the default leaves it out
    assert code == 0, out
    assert out.count("TPV 3") >= 5 and "ATT" in out


@pytest.mark.gpsd
def test_gst_with_hdt_is_what_breaks_gpsd_3_22(tmp_path):
    """Why GST is not a default: with GST and HDT together gpsd 3.22 writes ATT reports that are
    not JSON, and its Python client raises. (gpsd 3.23 fixed it: there only the JSON is checked.)"""
    require_tools("gpsd", "gpspipe")
    watch = serve_and_watch(tmp_path, ["--lat", str(LAT), "--lon", str(LON), "--alt", "55", "--heading", str(TRACK),
                                       "--sigma", "2.5", "--sentences", "GGA,RMC,VTG,GSA,GST,HDT"], 4.0,
                            client_reports=25)
    lines, (code, out) = watch.lines, watch.client
    broken = []
    for line in lines:
        try:
            json.loads(line)
        except json.JSONDecodeError:
            broken.append(line)
    if gpsd_version() >= (3, 23):
        assert not broken and code == 0
        return
    assert broken and all('"class":"ATT"' in line for line in broken)
    assert code != 0 and "json_error" in out
