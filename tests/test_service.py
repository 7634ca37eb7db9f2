"""``edge run`` as on the robot: a pseudo-terminal GPS, a video file camera, the emulated
compass; the real gpsd reads its NMEA as a fix; systemd's notifications; SIGTERM; the unit."""

from __future__ import annotations

import os
import re
import shutil
import socket
import subprocess
import threading
from pathlib import Path

import pytest
from conftest import require_tools, skip_or_fail

from edge.loop.sdnotify import Notifier
from edge_tools.bench_service import run_check

ROOT = Path(__file__).resolve().parents[1]


def require_systemd_analyze() -> None:
    if shutil.which("systemd-analyze") is None:
        skip_or_fail("systemd-analyze not installed (Debian: systemd)", "SYSTEMD")


@pytest.mark.gpsd
def test_gpsd_reads_the_service_as_a_fix_and_sigterm_stops_it(tmp_path):
    require_tools("gpsd", "gpspipe")
    sock_path = str(tmp_path / "notify.sock")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(sock_path)
    sock.settimeout(0.2)
    messages, done = [], threading.Event()

    def listen():                            # as systemd does: read every notification at once
        while not done.is_set():
            try:
                messages.append(sock.recv(4096).decode())
            except TimeoutError:
                continue

    listener = threading.Thread(target=listen, daemon=True)
    listener.start()
    try:
        # 14 s: on the shipped map the clip's 6 s stretch (area 1's first metres) gives vision no
        # fix strong enough to place the filter, so the first fix waits for GPS's 5 s of good epochs
        result = run_check(seconds=14, models=str(ROOT / "models"), workdir=str(tmp_path / "work"),
                           progress=lambda *a: None, notify_socket=sock_path, watchdog_s=2.0)
    finally:
        done.set()
        listener.join(1.0)
        sock.close()
    # no fix until the filter has a trusted source (GPS after 5 s of good epochs, or a vision fix
    # strong enough to place it), then a 3D fix in every report
    assert result["tpv_with_fix"] >= 20 and result["modes_after_first_fix"] == [3], result
    assert result["tpv_before_first_fix"] <= 8 * 5, result       # within 8 s at 5 Hz
    assert result["fix_span_s"] >= 6 and result["max_offset_from_gps_m"] < 30
    assert result["service_alive_until_sigterm"] and result["exit_code"] == 0 and result["stop_s"] < 2.0
    stopped = next(line for line in result["service_log_tail"] if "edge run: stopped" in line)
    steps = re.search(r"(\d+) visual odometry steps", stopped)   # its own thread, on every frame it can take
    assert steps and int(steps.group(1)) >= 50, stopped
    text = "\n".join(messages)
    assert messages[0].startswith("READY=1") and "STATUS=" in messages[0]
    assert text.count("WATCHDOG=1") >= 8            # every second at a 2 s watchdog: 12 s of reports
    assert "STOPPING=1" in messages[-1]
    assert (tmp_path / "work" / "run.mcap").stat().st_size > 0


def test_the_notifier_speaks_the_protocol_to_an_abstract_socket():
    name = f"edge-test-{os.getpid()}"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind("\0" + name)
    sock.settimeout(2.0)
    try:
        n = Notifier({"NOTIFY_SOCKET": "@" + name, "WATCHDOG_USEC": "3000000"})
        assert n.enabled and n.watchdog_s == 3.0
        assert n.ready("up") and n.watchdog()
        assert sock.recv(100) == b"READY=1\nSTATUS=up" and sock.recv(100) == b"WATCHDOG=1"
    finally:
        sock.close()
    quiet = Notifier({})
    assert not quiet.enabled and not quiet.ready("x") and quiet.watchdog_s is None


def _unit_here(tmp_path) -> Path:
    """The shipped unit with its /opt/edge paths pointed at this checkout (verify checks them)."""
    text = (ROOT / "systemd" / "edge.service").read_text().replace("/opt/edge", str(ROOT))
    path = tmp_path / "edge.service"
    path.write_text(text)
    return path


def test_the_unit_verifies_and_its_exposure_is_at_most_3(tmp_path):
    require_systemd_analyze()
    unit = _unit_here(tmp_path)
    if not (ROOT / ".venv" / "bin" / "edge").exists():
        skip_or_fail("the unit's ExecStart names .venv/bin/edge: make test creates it", "SYSTEMD")
    v = subprocess.run(["systemd-analyze", "verify", str(unit)], capture_output=True, text=True, timeout=60)
    assert v.returncode == 0, v.stderr
    s = subprocess.run(["systemd-analyze", "security", "--offline=true", str(unit)], capture_output=True,
                       text=True, timeout=60)
    m = re.search(r"Overall exposure level for edge.service: ([0-9.]+)", s.stdout + s.stderr)
    assert m, s.stdout[-500:]
    assert float(m.group(1)) <= 3.0
    text = unit.read_text()
    for line in ("Type=notify", "WatchdogSec=", "Restart=on-failure", "NoNewPrivileges=yes", "ProtectSystem=strict",
                 "PrivateTmp=yes", "DevicePolicy=closed", "PrivateNetwork=yes"):
        assert line in text
