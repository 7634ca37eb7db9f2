"""The emitter and its sinks, read back over real pseudo-terminals and sockets."""

from __future__ import annotations

import datetime as dt
import os
import socket
import subprocess
import sys
import threading
import time

import pytest
import serial

from firmware_bridge.gps_serial import GpsSerialConfig, SerialGpsReader
from firmware_bridge.nmea.encode import encode_epoch
from firmware_bridge.nmea.fix import GpsFix
from firmware_bridge.nmea.reader import NmeaReader
from firmware_bridge.nmea.sentences import GGA, RMC
from firmware_bridge.nmea_out.emitter import NmeaEmitter, fix_window_s, line_budget
from firmware_bridge.nmea_out.sinks import PtySink, SerialSink, TcpSink


def koganei(utc: dt.datetime) -> GpsFix:
    return GpsFix(utc=utc, lat_deg=35.7101234, lon_deg=139.5212345, alt_msl_m=55.0, quality=1,
                  satellites=9, hdop=0.9, speed_mps=1.2, course_deg=87.5, heading_deg=88.0,
                  sigma_lat_m=2.0, sigma_lon_m=2.5, sigma_alt_m=4.0)


def collect(reader: SerialGpsReader, stop: threading.Event, out: list) -> threading.Thread:
    def run():
        for event in reader.sentences(stop):
            out.append(event)

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread


def wait_connected(reader, timeout=5.0):
    deadline = time.monotonic() + timeout
    while reader.stats.state != "connected":
        assert time.monotonic() < deadline, reader.stats
        time.sleep(0.02)


def test_pty_stream_at_10_hz_keeps_rmc_and_gga_of_an_epoch_within_150_ms(tmp_path):
    link = tmp_path / "gps"
    sink = PtySink(link)
    assert link.is_symlink() and os.readlink(link) == sink.device
    emitter = NmeaEmitter([sink], rate_hz=10.0)
    reader = SerialGpsReader(GpsSerialConfig(str(link), baud=115200))
    stop, got = threading.Event(), []
    thread = collect(reader, stop, got)
    wait_connected(reader)
    emitter.run(koganei, threading.Event(), duration_s=2.0)
    time.sleep(0.3)
    stop.set()
    thread.join(5)
    emitter.close()
    assert not link.exists()
    epochs: dict = {}
    for s in got:
        if isinstance(s, (GGA, RMC)):
            epochs.setdefault(s.time, {})[s.kind] = s.t_mono
    complete = [e for e in epochs.values() if len(e) == 2]
    assert 17 <= len(complete) <= 21, len(complete)
    assert max(abs(e["GGA"] - e["RMC"]) for e in complete) <= 0.150
    times = sorted(epochs)
    spacing = [(dt.datetime.combine(dt.date.today(), b) - dt.datetime.combine(dt.date.today(), a)).total_seconds()
               for a, b in zip(times, times[1:])]
    assert all(abs(s - 0.1) < 1e-6 for s in spacing)  # advancing times on the 10 Hz grid
    assert reader.reader.stats.rejected == {}


def test_pty_link_never_replaces_a_regular_file(tmp_path):
    path = tmp_path / "gps"
    path.write_text("precious")
    with pytest.raises(FileExistsError):
        PtySink(path)
    assert path.read_text() == "precious"


def test_stale_link_is_replaced(tmp_path):
    link = tmp_path / "gps"
    os.symlink("/dev/pts/does-not-exist", link)
    sink = PtySink(link)
    assert os.readlink(link) == sink.device
    sink.close()


def test_nobody_reading_never_blocks_and_a_late_reader_gets_fresh_data(tmp_path):
    sink = PtySink(tmp_path / "gps")  # the default backlog limit
    base = dt.datetime(2026, 12, 13, 1, 0, 0, tzinfo=dt.timezone.utc)
    epochs = [b"".join(encode_epoch(koganei(base + dt.timedelta(seconds=k)))) for k in range(200)]
    start = time.monotonic()
    for epoch in epochs:
        assert sink.write(epoch)
    assert time.monotonic() - start < 1.0 and sink.dropped > 0
    with serial.Serial(str(tmp_path / "gps"), 9600, timeout=0.5) as port:
        sink.write(epochs[-1])
        data = port.read(65536)
    reader = NmeaReader()
    reader.feed(data)
    reader.flush()
    received = reader.take_fixes()
    assert received and received[-1].utc == base + dt.timedelta(seconds=199)
    assert len(data) <= 4096 + len(epochs[-1])  # a few seconds of old epochs at most, not 200
    sink.close()


def test_epoch_times_follow_the_wall_clock_even_when_replayed_fast(tmp_path):
    from firmware_bridge.nmea_out.emitter import replay_fixes
    from firmware_bridge.nmea_out.sinks import FileSink

    base = dt.datetime(2026, 12, 13, 1, 0, 0, tzinfo=dt.timezone.utc)
    recorded = [koganei(base + dt.timedelta(seconds=k)) for k in range(60)]
    sent = []
    emitter = NmeaEmitter([FileSink(tmp_path / "out.nmea")], rate_hz=10.0)
    replay_fixes(emitter, recorded, threading.Event(), speed=30.0,
                 on_epoch=lambda fix, data: sent.append((time.time(), fix.utc)))
    emitter.close()
    lags = [wall - utc.timestamp() for wall, utc in sent]
    assert all(-0.001 <= lag < 0.05 for lag in lags), (min(lags), max(lags))
    assert [u for _, u in sent] == sorted({u for _, u in sent})


def test_a_closed_tcp_sink_refuses_quietly():
    sink = TcpSink(0)
    sink.close()
    assert sink.write(b"$GPHDT,1.0,T*00\r\n") is False


def test_tcp_clients_on_localhost_receive_whole_epochs():
    sink = TcpSink(0)
    assert sink.host == "127.0.0.1"
    emitter = NmeaEmitter([sink], rate_hz=5.0)
    client = socket.create_connection(("127.0.0.1", sink.port), timeout=2)
    base = dt.datetime(2026, 12, 13, 1, 0, 0, tzinfo=dt.timezone.utc)
    sent = b"".join(emitter.emit(koganei(base + dt.timedelta(seconds=k))) for k in range(3))
    received = b""
    while len(received) < len(sent):
        received += client.recv(65536)
    assert received.endswith(sent[-200:]) and sink.client_count == 1
    client.close()
    emitter.emit(koganei(base + dt.timedelta(seconds=9)))
    emitter.emit(koganei(base + dt.timedelta(seconds=10)))
    assert sink.client_count == 0  # a closed client is dropped, nothing raised
    emitter.close()


def test_serial_line_budget_follows_the_baud_rate():
    epoch = encode_epoch(koganei(dt.datetime(2026, 12, 13, tzinfo=dt.timezone.utc)))
    slow = line_budget(epoch, 4800, 1.0)
    assert slow.fits and not slow.ardupilot_ok  # ~160 ms from GGA to VTG at 4800 baud
    assert line_budget(epoch, 9600, 1.0).ardupilot_ok
    assert not line_budget(epoch, 4800, 10.0).fits
    gga_rmc = encode_epoch(koganei(dt.datetime(2026, 12, 13, tzinfo=dt.timezone.utc)), ["GGA", "RMC"])
    assert fix_window_s(gga_rmc, 9600) == pytest.approx(len(gga_rmc[1]) * 10 / 9600)


def test_rate_outside_1_to_10_hz_is_refused():
    with pytest.raises(ValueError, match="between 1 and 10"):
        NmeaEmitter([], rate_hz=20)
    with pytest.raises(ValueError, match="between 1 and 10"):
        NmeaEmitter([], rate_hz=0.5)


def test_serve_refuses_a_serial_line_too_slow_for_its_epochs(tmp_path):
    master, slave = os.openpty()
    try:
        result = subprocess.run(
            [sys.executable, "-m", "edge_cli.main", "nmea", "serve", "--serial", os.ttyname(slave),
             "--baud", "4800", "--rate", "10", "--lat", "35.71", "--lon", "139.52", "--heading", "90",
             "--sigma", "2", "--duration", "1"],
            capture_output=True, text=True, timeout=30,
        )
    finally:
        os.close(master)
        os.close(slave)
    assert result.returncode == 2
    assert "the line carries 480 B/s at 4800 baud" in result.stderr and "Traceback" not in result.stderr


def _six_sentence_epochs(n: int) -> list[bytes]:
    base = dt.datetime(2026, 12, 13, 1, 0, 0, tzinfo=dt.timezone.utc)
    return [b"".join(encode_epoch(koganei(base + dt.timedelta(seconds=k)))) for k in range(n)]


def test_serial_sink_at_9600_baud_sends_whole_epochs_and_drops_the_oldest_never_the_newest():
    """Issue 14 item 8: six sentences (~310 B, 320 ms at 9600 baud) every 200 ms. The line carries
    each epoch whole; an epoch still waiting when a newer one comes is dropped and counted; the
    newest always goes out; nothing queues up behind the line."""
    master, slave = os.openpty()
    import tty

    tty.setraw(master)
    got, stop = [], threading.Event()

    def read():
        import select

        while not stop.is_set():
            if not select.select([master], [], [], 0.02)[0]:
                continue
            try:
                data = os.read(master, 4096)
            except OSError:
                return
            got.append((time.monotonic(), data))

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    sink = SerialSink(os.ttyname(slave), 9600)
    epochs = _six_sentence_epochs(15)
    sent_at = []
    start = time.monotonic()
    for k, epoch in enumerate(epochs):
        time.sleep(max(start + 0.2 * k - time.monotonic(), 0.0))
        sent_at.append(time.monotonic())
        assert sink.write(epoch)
    sink.close()
    time.sleep(0.1)
    stop.set()
    os.close(slave)
    reader.join(2)
    os.close(master)
    stream = b"".join(d for _, d in got)
    nmea = NmeaReader()
    nmea.feed(stream)
    nmea.flush()
    assert nmea.stats.rejected == {}                              # no half sentence ever
    received = [f.utc.second for f in nmea.take_fixes()]
    assert received == sorted(received) and received[-1] == 14    # in order; the newest arrived
    assert stream == b"".join(epochs[k] for k in received)        # whole epochs, back to back
    assert sink.dropped == len(epochs) - len(received) == sink.drops["superseded"] > 0
    assert sink.epochs == len(received)
    elapsed = got[-1][0] - got[0][0]
    assert len(stream) <= 960 * elapsed + len(epochs[0])          # paced at the line's 960 B/s
    # nothing waits behind the line: the newest epoch is out within two epochs' wire time
    assert got[-1][0] - sent_at[-1] < 2 * len(epochs[-1]) * 10 / 9600 + 0.1


def test_a_serial_sink_whose_port_vanishes_counts_what_it_drops():
    master, slave = os.openpty()
    sink = SerialSink(os.ttyname(slave), 115200)
    sink._serial.close()                       # as a USB unplug leaves it: the next write fails
    os.close(slave)
    os.close(master)
    for epoch in _six_sentence_epochs(3):
        sink.write(epoch)
        time.sleep(0.05)
    sink.close()
    assert sink.epochs == 0 and sink.dropped == 3 and set(sink.drops) <= {"port_down", "superseded"}
