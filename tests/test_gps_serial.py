"""The serial GPS reader against real pseudo-terminals: baud detection, unplug, stamps."""

from __future__ import annotations

import datetime as dt
import json
import os
import random
import subprocess
import sys
import termios
import threading
import time
from pathlib import Path

import pytest

from firmware_bridge.gps_serial import GpsSerialConfig, SerialGpsReader
from firmware_bridge.nmea.encode import encode_epoch
from firmware_bridge.nmea.fix import GpsFix
from firmware_bridge.nmea.sentences import GGA

BASE = dt.datetime(2026, 12, 13, 1, 0, 0, tzinfo=dt.timezone.utc)
SPEEDS = {getattr(termios, f"B{b}"): b for b in (4800, 9600, 19200, 38400, 57600, 115200, 230400)}


def epoch(k: int) -> bytes:
    fix = GpsFix(utc=BASE + dt.timedelta(seconds=k * 0.1), lat_deg=35.71, lon_deg=139.52,
                 alt_msl_m=50.0, quality=1, satellites=8, hdop=1.0)
    return b"".join(encode_epoch(fix, ["GGA", "RMC"]))


class FakeReceiver:
    """A GPS on the master side of a pseudo-terminal, linked at ``link``.

    With ``baud`` set it behaves like a real UART: while the line is configured at any
    other rate (as the reader sets it through termios), what arrives is garbage.
    ``unplug`` closes the pseudo-terminal and removes the link, ``plug`` makes a new one.
    """

    def __init__(self, link: Path, baud: int | None = None, period_s: float = 0.1):
        self.link, self.baud, self.period_s = link, baud, period_s
        self.k = 0
        self.sent_after_plug: list[int] = []
        self.sent_at: dict[int, float] = {}  # epoch number -> host time its bytes were written
        self.extra = b""  # sent after every epoch (a poison sentence)
        self.burst = b""  # sent once, whole, after the next epoch
        self.plugged_at: float | None = None
        self._fd = None
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._rng = random.Random(1)
        self.plug()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def plug(self) -> None:
        master, slave = os.openpty()
        tmp = self.link.with_suffix(".tmp")
        os.symlink(os.ttyname(slave), tmp)
        os.replace(tmp, self.link)
        os.close(slave)
        os.set_blocking(master, False)
        with self._lock:
            self._fd = master
            self.plugged_at = time.monotonic()
            self.sent_after_plug = []

    def unplug(self) -> None:
        with self._lock:
            os.close(self._fd)
            self._fd = None
            self.link.unlink()

    def _line_baud(self) -> int | None:
        try:
            return SPEEDS.get(termios.tcgetattr(self._fd)[5])
        except termios.error:
            return None

    def _run(self) -> None:
        while not self._stop.wait(self.period_s):
            with self._lock:
                if self._fd is None:
                    continue
                data = epoch(self.k)
                if self.baud is not None and self._line_baud() != self.baud:
                    data = bytes(self._rng.randrange(256) for _ in range(len(data)))
                try:
                    os.write(self._fd, data + self.extra)
                    self.sent_after_plug.append(self.k)
                    self.sent_at[self.k] = time.monotonic()
                except OSError:  # nobody has the slave open yet
                    pass
                self.k += 1
                burst, self.burst = self.burst, b""
                while burst:  # as a UART would: all of it, as fast as the reader drains it
                    try:
                        burst = burst[os.write(self._fd, burst):]
                    except BlockingIOError:
                        time.sleep(0.001)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)
        if self._fd is not None:
            self.unplug()


def run_reader(reader, stop, kind: str = "sentences", stall_after: int | None = None, stall_s: float = 0.0):
    """(arrival time, item) for each sentence (or fix) the reader yields, on a thread; the consumer
    stalls once, after ``stall_after`` items, if asked."""
    got = []

    def loop():
        for s in getattr(reader, kind)(stop):
            got.append((time.monotonic(), s))
            if stall_after is not None and len(got) == stall_after:
                time.sleep(stall_s)

    thread = threading.Thread(target=loop, daemon=True)
    thread.start()
    return got, thread


def seq(item: GGA | GpsFix) -> int:
    """The FakeReceiver's epoch number of a GGA or a fix, from its time of day."""
    t = item.time if isinstance(item, GGA) else item.time_of_day
    return round(((t.hour - 1) * 3600 + t.minute * 60 + t.second + t.microsecond / 1e6) / 0.1)


@pytest.mark.slow              # seconds of real time on the pseudo-terminal
def test_baud_detection_finds_the_receivers_rate(tmp_path):
    gps = FakeReceiver(tmp_path / "gps", baud=38400)
    reader = SerialGpsReader(GpsSerialConfig(str(tmp_path / "gps"), detect_window_s=0.6))
    stop = threading.Event()
    got, thread = run_reader(reader, stop)
    deadline = time.monotonic() + 10
    while not any(isinstance(s, GGA) for _, s in got) and time.monotonic() < deadline:
        time.sleep(0.05)
    stop.set()
    thread.join(5)
    gps.close()
    assert reader.stats.baud == 38400
    assert set(reader.stats.detect_attempts) == {4800, 9600, 38400}
    assert reader.reader.stats.framer.noise_bytes > 0  # the garbage heard at wrong rates


def test_sentences_carry_monotonic_arrival_stamps(tmp_path):
    gps = FakeReceiver(tmp_path / "gps")
    reader = SerialGpsReader(GpsSerialConfig(str(tmp_path / "gps"), baud=9600))
    stop = threading.Event()
    before = time.monotonic()
    got, thread = run_reader(reader, stop)
    time.sleep(1.0)
    stop.set()
    thread.join(5)
    gps.close()
    stamps = [s.t_mono for _, s in got]
    assert len(stamps) >= 10
    assert all(before <= t <= after for t, (after, _) in zip(stamps, got))
    assert stamps == sorted(stamps)


@pytest.mark.slow              # seconds of real time on the pseudo-terminal
def test_unplugged_gps_is_read_again_within_2_s_and_nothing_is_lost_after(tmp_path):
    gps = FakeReceiver(tmp_path / "gps")
    reader = SerialGpsReader(GpsSerialConfig(str(tmp_path / "gps")))
    stop = threading.Event()
    got, thread = run_reader(reader, stop)
    time.sleep(1.0)
    assert any(isinstance(s, GGA) for _, s in got)
    gps.unplug()
    time.sleep(1.5)  # long enough for the reader's backoff to grow
    gps.plug()
    returned = gps.plugged_at
    time.sleep(3.0)
    stop.set()
    thread.join(5)
    gps.close()
    assert reader.stats.disconnects >= 1 and reader.stats.connects >= 2
    after = [(t, s) for t, s in got if t > returned and isinstance(s, GGA)]
    assert after, "nothing read after the GPS came back"
    assert after[0][0] - returned < 2.0
    first = seq(after[0][1])
    received = [seq(s) for _, s in after]
    expected = [k for k in gps.sent_after_plug if first <= k <= received[-1]]
    assert received == expected  # every epoch sent after the first one read, in order


# -- issue 14: poison sentences, crafted bytes and a stalled reader -----------------------

ISSUE_14_GGA = b"$GPGGA,123510,4807.038,N,,,1,08,0.9,545.4,M,46.9,M,,*27\r\n"  # empty longitude
ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow              # seconds of real time on the pseudo-terminal
def test_the_issues_half_position_gga_is_refused_and_the_reader_goes_on(tmp_path):
    gps = FakeReceiver(tmp_path / "gps")
    gps.extra = ISSUE_14_GGA
    reader = SerialGpsReader(GpsSerialConfig(str(tmp_path / "gps"), baud=9600))
    stop = threading.Event()
    got, thread = run_reader(reader, stop, "fixes")
    time.sleep(1.5)
    stop.set()
    thread.join(5)
    gps.close()
    assert len(got) >= 8
    assert all(f.has_fix and f.lat_deg is not None and f.lon_deg is not None for _, f in got)
    refusals = reader.reader.stats.malformed_by_reason["GGA.position:half_position"]
    assert refusals >= len(got) and reader.reader.stats.rejected["malformed"] == refusals


def test_edge_gps_read_survives_the_issues_gga(tmp_path):
    gps = FakeReceiver(tmp_path / "gps")
    gps.extra = ISSUE_14_GGA
    try:
        result = subprocess.run([sys.executable, "-m", "edge_cli.main", "gps", "read", "--port", str(tmp_path / "gps"),
                                 "--baud", "9600", "--count", "5", "--json"], capture_output=True, text=True,
                                timeout=60, cwd=ROOT)
    finally:
        gps.close()
    assert result.returncode == 0, result.stderr
    rows = [json.loads(line) for line in result.stdout.splitlines()]
    assert len(rows) == 5 and all(r["has_fix"] and r["lon_deg"] is not None for r in rows)
    assert "GGA.position:half_position" in result.stderr and "Traceback" not in result.stderr


@pytest.mark.slow              # seconds of real time on the pseudo-terminal
def test_a_45_kb_burst_of_false_rtcm_headers_does_not_blank_the_gps(tmp_path):
    gps = FakeReceiver(tmp_path / "gps")
    reader = SerialGpsReader(GpsSerialConfig(str(tmp_path / "gps"), baud=115200))
    stop = threading.Event()
    got, thread = run_reader(reader, stop, "fixes")
    time.sleep(1.0)
    gps.burst = b"\xd3\x03\xff" * 15000  # 11.7 s without GPS before
    burst_sent = time.monotonic()
    time.sleep(2.0)
    stop.set()
    thread.join(5)
    gps.close()
    after = [t for t, _ in got if t > burst_sent]
    assert after, "no fix after the burst"
    gaps = [b - a for a, b in zip([burst_sent] + after, after)]
    assert max(gaps) < 1.0, f"GPS blank for {max(gaps):.2f} s"
    assert reader.reader.stats.framer.noise_bytes >= 45000
    late = [t - gps.sent_at[seq(f)] for t, f in got]
    assert max(late) < 1.0 + 0.3


@pytest.mark.slow              # seconds of real time on the pseudo-terminal
def test_epochs_that_waited_in_the_ports_buffer_are_dropped_not_delivered_late(tmp_path):
    gps = FakeReceiver(tmp_path / "gps")
    reader = SerialGpsReader(GpsSerialConfig(str(tmp_path / "gps"), baud=9600, max_age_s=1.0))
    stop = threading.Event()
    got, thread = run_reader(reader, stop, "fixes", stall_after=5, stall_s=2.5)  # 25 epochs pile up unread
    time.sleep(5.0)
    stop.set()
    thread.join(5)
    gps.close()
    ages = [t - gps.sent_at[seq(f)] for t, f in got]
    assert len(got) >= 20 and max(ages) < 1.0 + 0.3, max(ages)  # the epoch's own 0.1 s and the idle close
    assert reader.stats.stale_epochs >= 10 and reader.stats.max_stale_s > 1.0
    seqs = [seq(f) for _, f in got]
    assert seqs == sorted(seqs) and seqs[-1] - seqs[5] > 15  # fresh epochs flow again after the stall


def test_link_delay_sees_a_backlog_and_forgives_drift_jumps_and_midnight():
    from firmware_bridge.gps_serial import LinkDelay

    def tod(s: float) -> dt.time:
        s %= 86400
        return dt.time(int(s // 3600), int(s // 60 % 60), int(s % 60), int(round(s % 1 * 1e6)) % 1_000_000)

    link = LinkDelay()
    assert [round(link.lateness(100.0 + k * 1.005, tod(k), 1.0), 3) for k in range(60)] == [0.0] * 60  # 0.5 % slow
    backlog = [round(link.lateness(163.0, tod(60 + k), 1.0), 1) for k in range(3)]  # read at once after a stall
    assert backlog[0] > 1.5 and backlog == sorted(backlog, reverse=True)
    assert link.lateness(164.0, tod(63.7), 1.0) < 0.1  # fresh again
    jumped = [link.lateness(165.0 + k, tod(10.0 + k), 1.0) for k in range(4)]  # the receiver's clock jumps back
    assert jumped[0] > 50 and jumped[1] > 50 and jumped[2:] == [0.0, 0.0]  # taken afresh after 1 s
    assert link.lateness(170.0, tod(1000.0), 1.0) == 0.0  # and forward
    wrap = LinkDelay()
    assert [wrap.lateness(5.0 + k, tod(86398.0 + k), 1.0) for k in range(5)] == [0.0] * 5
