"""``edge bench service``: the service end to end on this machine, as on the robot.

A pseudo-terminal GPS (``edge nmea serve``), a video file as the camera (frames of a simulated
drive), the emulated compass on its register-level emulator, and ``edge run`` publishing NMEA
on another pseudo-terminal that the real gpsd reads; ``gpspipe`` collects gpsd's reports for
``seconds``; then SIGTERM, timed.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def make_clip(out_dir: Path, seconds: float = 6.0, seed: int = 5) -> tuple[Path, dict]:
    """A short simulated drive as an MJPG video file; its first true pose."""
    import cv2

    from sim.session import generate_session

    from edge.session import format as fmt
    from edge.session.reader import SessionReader

    session = out_dir / "clip.mcap"
    generate_session(session, "clear", seconds, seed=seed, progress=None)
    reader = SessionReader(session)
    video = out_dir / "camera.avi"
    writer = None
    for m in reader.messages([fmt.TOPIC_IMAGE]):
        img = cv2.imdecode(np.frombuffer(m.data.data, np.uint8), cv2.IMREAD_COLOR)
        if writer is None:
            writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (img.shape[1], img.shape[0]))
        writer.write(img)
    writer.release()
    first = next(reader.messages([fmt.TOPIC_TRUTH_FIX])).data
    return video, {"lat": first.latitude, "lon": first.longitude, "heading_deg": math.degrees(first.heading)}


def write_config(path: Path, video: Path, gps_port: Path, out_pty: Path, mcap: Path, models: str,
                 heading_deg: float) -> None:
    path.write_text(f"""
[camera]
source = "{video}"
rate_hz = 10.0
loop_file = true
height_m = 1.25

[gps]
port = "{gps_port}"

[compass]
bus = "emulated"
emulated_heading_deg = {(heading_deg + 7.6) % 360.0:.2f}

[vision]
models = "{models}"

[output]
nmea = ["pty:{out_pty}"]
mcap = "{mcap}"
""")


def _wait_for(path: Path, proc: subprocess.Popen, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not path.exists():
        if proc.poll() is not None:
            raise RuntimeError(f"{what} exited with code {proc.returncode}")
        if time.monotonic() > deadline:
            raise TimeoutError(f"no {path} after {timeout:g} s ({what})")
        time.sleep(0.05)


def terminate_timed(proc: subprocess.Popen, timeout_s: float) -> tuple[int | None, float]:
    """SIGTERM ``proc`` and wait up to ``timeout_s``; past that, SIGABRT (faulthandler says where it
    hangs), then kill. Returns (exit code, None if it had to be killed; seconds it took)."""
    t0 = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    try:
        rc = proc.wait(timeout_s)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGABRT)
        time.sleep(1.0)
        proc.kill()
        rc = None
    return rc, time.monotonic() - t0


def run_check(seconds: float = 60.0, models: str = "models", workdir: str | None = None, progress=print,
              notify_socket: str | None = None, watchdog_s: float = 4.0) -> dict:
    """The check; ``notify_socket``: run the service as systemd would, with $NOTIFY_SOCKET and a
    watchdog of ``watchdog_s``."""
    for tool in ("gpsd", "gpspipe"):
        if shutil.which(tool) is None:
            raise FileNotFoundError(f"{tool} is not installed (Debian: apt-get install gpsd gpsd-clients)")
    work = Path(workdir or tempfile.mkdtemp(prefix="edge-service-"))
    work.mkdir(parents=True, exist_ok=True)
    progress(f"service check in {work}: rendering a camera clip")
    video, pose = make_clip(work)
    gps_in, out_pty, mcap, cfg = work / "gps-in", work / "edge-nmea", work / "run.mcap", work / "edge.toml"
    write_config(cfg, video, gps_in, out_pty, mcap, str(Path(models).resolve()), pose["heading_deg"])
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    procs, logs = [], []

    def log_file(name: str):
        handle = open(work / name, "w")  # noqa: SIM115 - the child writes it; closed at the end
        logs.append(handle)
        return handle

    try:
        serve = subprocess.Popen([sys.executable, "-m", "edge_cli.main", "nmea", "serve", "--pty", str(gps_in),
                                  "--lat", f"{pose['lat']:.8f}", "--lon", f"{pose['lon']:.8f}", "--alt", "60",
                                  "--rate", "1", "--talker", "GP", "--sigma", "3.0"],
                                 stderr=log_file("gps-in.log"), text=True, env=env)
        procs.append(serve)
        _wait_for(gps_in, serve, 20, "edge nmea serve")
        run_env = dict(env)
        if notify_socket:
            run_env.update(NOTIFY_SOCKET=notify_socket, WATCHDOG_USEC=str(int(watchdog_s * 1e6)))
        run_log = work / "edge-run.log"
        run = subprocess.Popen([sys.executable, "-X", "faulthandler", "-m", "edge_cli.main", "run", "--config",
                                str(cfg)], stderr=log_file(run_log.name), text=True, env=run_env)
        procs.append(run)
        _wait_for(out_pty, run, 60, "edge run")
        port = _free_port()
        gpsd = subprocess.Popen(["gpsd", "-N", "-n", "-b", "-S", str(port), str(out_pty)],
                                stderr=log_file("gpsd.log"), text=True)
        procs.append(gpsd)
        time.sleep(0.5)
        progress(f"gpsd reads {out_pty}; collecting {seconds:g} s of reports")
        started = time.monotonic()
        pipe = subprocess.run(["timeout", str(seconds), "gpspipe", "-w", f"localhost:{port}"],
                              capture_output=True, text=True)
        collected = time.monotonic() - started
        alive = run.poll() is None
        rc, stop_s = terminate_timed(run, 10.0)
        stderr = run_log.read_text()
    finally:
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
                try:
                    p.wait(5)
                except subprocess.TimeoutExpired:
                    p.kill()
        for handle in logs:
            handle.close()
    tpv = []
    for line in pipe.stdout.splitlines():
        try:
            msg = json.loads(line)
        except ValueError:
            continue
        if msg.get("class") == "TPV":
            tpv.append(msg)
    fixed = [m for m in tpv if m.get("mode", 0) >= 2 and "lat" in m]
    first = next((i for i, m in enumerate(tpv) if m.get("mode", 0) >= 2 and "lat" in m), len(tpv))
    times = [m["time"] for m in fixed if "time" in m]
    from edge.geodesy import haversine_m

    offsets = [haversine_m(pose["lat"], pose["lon"], m["lat"], m["lon"]) for m in fixed]
    return {"workdir": str(work), "seconds_collected": collected, "tpv": len(tpv), "tpv_with_fix": len(fixed),
            "modes": sorted({m.get("mode") for m in tpv}),
            "modes_after_first_fix": sorted({m.get("mode") for m in tpv[first:]}),
            "tpv_before_first_fix": first, "first_fix_time": times[0] if times else None,
            "last_fix_time": times[-1] if times else None,
            "fix_span_s": _span(times), "max_offset_from_gps_m": max(offsets) if offsets else None,
            "service_alive_until_sigterm": alive, "exit_code": rc, "stop_s": stop_s,
            "service_log_tail": stderr.strip().splitlines()[-3:]}


def _span(times: list[str]) -> float | None:
    if len(times) < 2:
        return None
    import datetime as dt

    a, b = (dt.datetime.fromisoformat(t.replace("Z", "+00:00")) for t in (times[0], times[-1]))
    return (b - a).total_seconds()
