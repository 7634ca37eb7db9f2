"""The serial GPS reader against real pseudo-terminals: baud detection, unplug, stamps."""

from __future__ import annotations

import datetime as dt
import os
import random
import termios
import threading
import time
from pathlib import Path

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
                    os.write(self._fd, data)
                    self.sent_after_plug.append(self.k)
                except OSError:  # nobody has the slave open yet
                    pass
                self.k += 1

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)
        if self._fd is not None:
            self.unplug()


def run_reader(reader, stop):
    got = []

    def loop():
        for s in reader.sentences(stop):
            got.append((time.monotonic(), s))

    thread = threading.Thread(target=loop, daemon=True)
    thread.start()
    return got, thread


def seq(sentence: GGA) -> int:
    t = sentence.time
    return round(((t.hour - 1) * 3600 + t.minute * 60 + t.second + t.microsecond / 1e6) / 0.1)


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
