"""``edge run`` on this machine as on the robot, with faults injected at its inputs.

A rig: a pseudo-terminal GPS fed here (good epochs every second, with poison bytes written
between them on a schedule), the compass on its register-level emulator, a video file as the
camera, and ``edge run`` publishing NMEA on another pseudo-terminal that is read back here with
the project's NMEA reader. While it runs, the service's resident memory, open descriptors and
threads are sampled from ``/proc``; at the end it is stopped with SIGTERM and its output session
tells which health transitions it made.

Used by the fault-injection replay (:mod:`.inject`) and the soak (:mod:`.soak`).
"""

from __future__ import annotations

import datetime as dt
import json
import math
import os
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from firmware_bridge.nmea.fix import GpsFix
from firmware_bridge.nmea.reader import NmeaReader
from firmware_bridge.nmea_out.emitter import NmeaEmitter

from ..bench_service import _wait_for, terminate_timed

GPS_SENTENCES = ("GGA", "RMC", "GSA", "GST")


@dataclass
class Poison:
    """Bytes written to the GPS line ``at_s`` seconds after the feed starts (between epochs)."""

    at_s: float
    name: str
    data: bytes


@dataclass
class Sample:
    """One look at the service from ``/proc``: seconds since start, resident memory (KiB),
    open file descriptors, threads."""

    t_s: float
    rss_kib: int
    fds: int
    threads: int


def proc_sample(pid: int, t_s: float) -> Sample | None:
    """The service's memory, descriptors and threads, or None once it has gone."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
        fds = len(os.listdir(f"/proc/{pid}/fd"))
    except OSError:
        return None
    values = {}
    for line in status.splitlines():
        key, _, rest = line.partition(":")
        if key in ("VmRSS", "Threads"):
            values[key] = int(rest.split()[0])
    return Sample(t_s, values.get("VmRSS", 0), fds, values.get("Threads", 0))


class RawPty:
    """A pseudo-terminal linked at ``link`` whose every byte is delivered, as a receiver's UART
    delivers it (no dropping of what the reader has not taken yet, unlike the NMEA sinks):
    ``write`` waits while the line's buffer is full, up to ``timeout_s``."""

    def __init__(self, link: Path):
        import tty

        self.link = Path(link)
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        os.set_blocking(self.master, False)
        os.symlink(os.ttyname(self.slave), self.link)
        self.short_writes = 0

    def write(self, data: bytes, timeout_s: float = 5.0) -> bool:
        view, deadline = memoryview(data), time.monotonic() + timeout_s
        while view:
            try:
                view = view[os.write(self.master, view):]
            except BlockingIOError:
                if time.monotonic() > deadline:
                    self.short_writes += 1
                    return False
                time.sleep(0.005)
        return True

    def close(self) -> None:
        if self.link.is_symlink():
            self.link.unlink()
        for fd in (self.master, self.slave):
            os.close(fd)


class GpsFeed:
    """A receiver on a pseudo-terminal: one epoch a second at a fixed position (the robot
    stands; the camera clip plays), and the poison schedule between epochs, every byte of it
    delivered (``sent_poison`` names only what reached the line whole)."""

    def __init__(self, link: Path, lat: float, lon: float, poison: list[Poison] = (), alt_m: float = 60.0,
                 stop_after_s: float | None = None):
        self.sink = RawPty(link)
        self.emitter = NmeaEmitter([], GPS_SENTENCES, "GP", 1.0)
        self.base = GpsFix(lat_deg=lat, lon_deg=lon, alt_msl_m=alt_m, geoid_sep_m=39.4, quality=1, satellites=10,
                           hdop=0.9, speed_mps=0.0, sigma_lat_m=3.0, sigma_lon_m=3.0, sigma_alt_m=4.5)
        self.poison = sorted(poison, key=lambda p: p.at_s)
        self.stop_after_s = stop_after_s
        self.sent_poison: list[str] = []
        self.epochs = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="gps-feed", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def _run(self) -> None:
        t0 = time.monotonic()
        pending = list(self.poison)
        k = 0
        while not self._stop.is_set():
            now = time.monotonic() - t0
            while pending and pending[0].at_s <= now:
                p = pending.pop(0)
                if self.sink.write(p.data):
                    self.sent_poison.append(p.name)
            if k <= now and (self.stop_after_s is None or now < self.stop_after_s):
                utc = dt.datetime.now(dt.timezone.utc).replace(microsecond=0)
                fix = GpsFix(**{**self.base.__dict__, "utc": utc})
                self.sink.write(b"".join(self.emitter.encode(fix)))
                self.epochs += 1
                k += 1
            elif k <= now:
                k += 1
            self._stop.wait(0.05)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(6.0)
        self.sink.close()


class OutputTap:
    """Reads the service's NMEA pseudo-terminal with the project's reader: every epoch it
    sends, with the host time it arrived."""

    def __init__(self, link: Path):
        self.link = link
        self.fixes: list[tuple[float, GpsFix]] = []
        self.reader = NmeaReader()
        self.bytes = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="nmea-tap", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def _run(self) -> None:
        fd = os.open(self.link, os.O_RDONLY | os.O_NOCTTY | os.O_NONBLOCK)
        try:
            while not self._stop.is_set():
                try:
                    data = os.read(fd, 4096)
                except BlockingIOError:
                    data = b""
                except OSError:
                    break
                if data:
                    self.bytes += len(data)
                    self.reader.feed(data, time.monotonic())
                    self.fixes.extend((f.t_mono or time.monotonic(), f) for f in self.reader.take_fixes())
                else:
                    if self.reader.epoch_open_since() is not None:
                        self.reader.close_epoch()
                        self.fixes.extend((f.t_mono or time.monotonic(), f) for f in self.reader.take_fixes())
                    self._stop.wait(0.02)
        finally:
            os.close(fd)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)


@dataclass
class RigResult:
    """What a rig run saw: the output epochs (arrival time, fix), /proc samples, the service's
    exit code, how long SIGTERM took, its stderr, its output session's health transitions."""

    seconds: float
    output_rate_hz: float
    fixes: list[tuple[float, GpsFix]]
    samples: list[Sample]
    exit_code: int | None
    alive_until_stop: bool
    stop_s: float
    stderr: str
    health: list[dict] = field(default_factory=list)
    poison_sent: list[str] = field(default_factory=list)
    t_start: float = 0.0
    summary: dict = field(default_factory=dict)          # ``edge run --json``'s summary at its exit
    output_rejected: dict = field(default_factory=dict)  # what the tap's reader refused of edge's NMEA

    @property
    def traceback(self) -> bool:
        return "Traceback" in self.stderr

    def gaps_s(self) -> list[float]:
        times = [t for t, _ in self.fixes]
        return [b - a for a, b in zip(times, times[1:])]

    def epochs_expected(self) -> int:
        """Epochs the output rate promises from the first epoch read to the end of the run."""
        if not self.fixes:
            return int(self.seconds * self.output_rate_hz)
        return int(round((self.t_start + self.seconds - self.fixes[0][0]) * self.output_rate_hz)) + 1


def write_rig_config(path: Path, video: Path, gps_port: Path, out_pty: Path, mcap: Path, models: str,
                     heading_deg: float, compass_extra: str = "", camera_loop: bool = True,
                     output_rate_hz: float = 5.0) -> None:
    path.write_text(f"""
[camera]
source = "{video}"
rate_hz = 10.0
loop_file = {"true" if camera_loop else "false"}

[gps]
port = "{gps_port}"

[compass]
bus = "emulated"
emulated_heading_deg = {(heading_deg + 7.6) % 360.0:.2f}
{compass_extra}

[vision]
models = "{models}"

[output]
nmea = ["pty:{out_pty}"]
rate_hz = {output_rate_hz}
mcap = "{mcap}"
""")


def read_health(mcap: Path) -> list[dict]:
    """The health transitions an output session recorded (sensor, old, new, reason, t_ns)."""
    from edge.session import format as fmt
    from edge.session.reader import SessionReader

    if not mcap.exists():
        return []
    out = []
    for m in SessionReader(mcap).messages([fmt.TOPIC_HEALTH]):
        out.append({**dict(m.data), "t_ns": m.log_time_ns})
    return out


def run_rig(work: Path, seconds: float, *, video: Path, pose: dict, models: str = "models",
            poison: list[Poison] = (), compass_extra: str = "", camera_loop: bool = True,
            gps_stop_after_s: float | None = None, sample_every_s: float = 5.0, output_rate_hz: float = 5.0,
            progress=None) -> RigResult:
    """Start the rig, run ``edge run`` for ``seconds`` after its first output epoch is due, stop it."""
    work.mkdir(parents=True, exist_ok=True)
    gps_in, out_pty, mcap, cfg = work / "gps-in", work / "edge-nmea", work / "run.mcap", work / "edge.toml"
    for stale in (gps_in, out_pty):
        if stale.is_symlink():
            stale.unlink()
    write_rig_config(cfg, video, gps_in, out_pty, mcap, str(Path(models).resolve()), pose["heading_deg"],
                     compass_extra=compass_extra, camera_loop=camera_loop, output_rate_hz=output_rate_hz)
    feed = GpsFeed(gps_in, pose["lat"], pose["lon"], list(poison), stop_after_s=gps_stop_after_s)
    log_path = work / "edge-run.log"
    samples: list[Sample] = []
    tap = None
    with open(log_path, "w") as log:
        summary_path = work / "summary.json"
        out = open(summary_path, "w")  # noqa: SIM115 - the child writes it; closed below
        run = subprocess.Popen([sys.executable, "-X", "faulthandler", "-m", "edge_cli.main", "run", "--config",
                                str(cfg), "--json"], stderr=log, stdout=out, text=True,
                               env={**os.environ, "PYTHONUNBUFFERED": "1"})
        try:
            _wait_for(out_pty, run, 90, "edge run")
            tap = OutputTap(out_pty)
            tap.start()
            feed.start()
            t0 = time.monotonic()
            next_sample, next_progress = t0, t0 + 60.0
            while time.monotonic() - t0 < seconds and run.poll() is None:
                now = time.monotonic()
                if now >= next_sample:
                    s = proc_sample(run.pid, now - t0)
                    if s is not None:
                        samples.append(s)
                    next_sample += sample_every_s
                if progress is not None and now >= next_progress:
                    next_progress += 60.0
                    last = samples[-1] if samples else None
                    progress(f"  {now - t0:5.0f}/{seconds:g} s: {len(tap.fixes)} epochs read"
                             + (f", RSS {last.rss_kib / 1024:.0f} MiB, {last.fds} fds, {last.threads} threads"
                                if last else ""))
                time.sleep(0.1)
            elapsed = time.monotonic() - t0
            alive = run.poll() is None
            rc, stop_s = terminate_timed(run, 15.0)
        finally:
            if run.poll() is None:
                run.kill()
            if tap is not None:
                tap.close()
            feed.close()
            out.close()
    try:
        summary = json.loads(summary_path.read_text() or "{}")
    except ValueError:
        summary = {}
    return RigResult(seconds=elapsed, output_rate_hz=output_rate_hz, fixes=list(tap.fixes) if tap else [],
                     samples=samples, exit_code=rc, alive_until_stop=alive, stop_s=stop_s,
                     stderr=log_path.read_text(), health=read_health(mcap), poison_sent=feed.sent_poison,
                     t_start=t0, summary=summary,
                     output_rejected=dict(tap.reader.stats.rejected) if tap else {})


def offset_m(fix: GpsFix, pose: dict) -> float:
    """Horizontal distance of an output fix from the rig's true position, m (inf without one)."""
    from edge.geodesy import haversine_m

    if not fix.has_fix or fix.lat_deg is None or fix.lon_deg is None:
        return math.inf
    return float(haversine_m(pose["lat"], pose["lon"], fix.lat_deg, fix.lon_deg))
