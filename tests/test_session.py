"""Sessions: the MCAP format, a simulated session's channels, and surviving SIGKILL."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
from pynmeagps import VALCKSUM, VALMSGID, NMEAReader

from edge.session.channels import compass_recording, labels, nmea_chunks
from edge_tools.session.evaluate import compass_against_truth
from edge.session.reader import SessionReader
from firmware_bridge.nmea.reader import NmeaReader
from sim.session import generate_session


@pytest.fixture(scope="module")
def clear_session(tmp_path_factory):
    path = tmp_path_factory.mktemp("s") / "clear.mcap"
    summary = generate_session(path, "clear", 8.0, seed=4, progress=None)
    return path, summary


def test_a_session_holds_every_channel_at_its_rate(clear_session):
    path, summary = clear_session
    info = SessionReader(path).info()
    ch = info["channels"]
    assert not info["recovered"] and info["duration_s"] == pytest.approx(8.0, abs=0.2)
    assert ch["/camera/image"]["messages"] == 80 and ch["/camera/image"]["rate_hz"] >= 10
    assert ch["/compass/raw"]["rate_hz"] == pytest.approx(75, abs=0.5)
    assert ch["/truth/fix"]["messages"] == 80 and "/compass/config" in ch and "/camera/calibration" in ch
    assert info["metadata"]["scenario"] == "clear" and info["metadata"]["camera"]["width"] == 320
    first = next(SessionReader(path).messages(["/camera/image"]))
    assert first.data.format == "jpeg" and first.data.data[:2] == b"\xff\xd8"
    from mcap.stream_reader import StreamReader

    with open(path, "rb") as handle:  # written in time order, as a live recording is
        times = [r.log_time for r in StreamReader(handle).records if type(r).__name__ == "Message"]
    assert len(times) > 500 and times == sorted(times)


def test_the_nmea_channel_is_what_a_receiver_sends(clear_session):
    path, _ = clear_session
    chunks = nmea_chunks(SessionReader(path))
    data = b"".join(c for _, c in chunks)
    for line in data.split(b"\r\n"):
        if line:
            NMEAReader.parse(line + b"\r\n", validate=VALCKSUM | VALMSGID)
    reader = NmeaReader()
    reader.feed(data)
    reader.flush()
    fixes = reader.take_fixes()
    assert len(fixes) == 7 and all(f.has_fix and f.utc is not None for f in fixes) and not reader.stats.rejected
    # Sentences of one epoch arrive one after another, as at 4800 baud.
    gaps = np.diff([t for t, _ in chunks])
    assert gaps.min() > 0.01


def test_the_compass_channel_replays_to_the_true_heading(clear_session):
    path, _ = clear_session
    reader = SessionReader(path)
    recording, config = compass_recording(reader)
    assert config["chip"] == "hmc5883l" and config["lsb_per_gauss"] == 1090
    _, err = compass_against_truth(reader)  # counts through the HMC5883L emulator and driver
    assert len(err) > 500 and err.mean() < 3.0


def test_session_info_command(clear_session):
    path, _ = clear_session
    result = subprocess.run([sys.executable, "-m", "edge_cli.main", "session", "info", str(path), "--json"],
                            capture_output=True, text=True, timeout=60)
    info = json.loads(result.stdout)
    assert info["channels"]["/gps/nmea"]["messages"] > 20 and info["duration_s"] > 7
    assert result.returncode == 0 and info["integrity"]["state"] == "intact" and info["integrity"]["data_crc"] == "ok"
    assert info["integrity"]["messages"] == sum(c["messages"] for c in info["channels"].values())


def test_urban_canyon_session_labels_its_spans(tmp_path):
    summary = generate_session(tmp_path / "u.mcap", "urban-canyon", 90.0, seed=3, progress=None, camera=False)
    spans = labels(SessionReader(tmp_path / "u.mcap"))
    assert spans == json.loads(json.dumps(summary["labels"]))
    assert spans and all(s["sensor"] == "gps" and s["kind"] == "multipath" for s in spans)


WRITER = textwrap.dedent("""
    import os, sys
    from edge.session.writer import SessionWriter
    w = SessionWriter(sys.argv[1], {"scenario": "kill-test"}, chunk_size=64 * 1024)
    k = 0
    while True:
        w.write("/truth/state", k * 10_000_000, {"east_m": k, "north_m": 0.0, "pad": os.urandom(3000).hex()})
        k += 1
        print(k, flush=True)
""")


def test_a_recording_killed_with_sigkill_keeps_all_but_the_last_chunk(tmp_path):
    path = tmp_path / "killed.mcap"
    child = subprocess.Popen([sys.executable, "-c", WRITER, str(path)], stdout=subprocess.PIPE, text=True)
    written = 0
    deadline = time.monotonic() + 60
    while written < 400 and time.monotonic() < deadline:
        written = int(child.stdout.readline())
    os.kill(child.pid, signal.SIGKILL)
    child.wait(10)
    # the pipe may hold lines the loop above had not read yet: the last one printed counts
    written = max([written] + [int(line) for line in child.stdout.read().split()])
    reader = SessionReader(path)
    assert reader.recovered and reader.metadata["scenario"] == "kill-test"
    assert reader.integrity.state == "truncated" and "cut short" in reader.integrity.summary()
    got = [int(m.data["east_m"]) for m in reader.messages(["/truth/state"])]
    per_chunk = 64 * 1024 // 6000 + 2  # messages are about 6 kB
    assert got == list(range(len(got)))  # nothing missing or damaged before the tear
    assert written - per_chunk <= len(got) <= written + 1
