"""Damaged sessions (issue 14, item 4): real files from the real writer, then damaged the way
the issue did it (single-bit flips, a zeroed 4 KiB block, a deleted range, a cut), and what is
no session at all (random bytes, an ONNX model, NMEA text, an empty file). Every flip is caught,
every intact chunk is read (those after the damage too), what was lost is counted and named,
and nothing is refused with a traceback."""

from __future__ import annotations

import json
import random
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest

from cli_runner import run_cli
from edge.session.reader import SessionError, SessionReader
from edge.session.scan import DATA_END_HEAD
from edge.session.writer import SessionWriter
from edge_tools.faults.session import fuzz, judge, quiet_reader, reference_messages, small_session

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def small(tmp_path_factory) -> tuple[Path, Counter]:
    """4 s in chunks of about 2 KiB: 24 KB, 270 messages in 14 chunks."""
    path = small_session(tmp_path_factory.mktemp("faults") / "small.mcap")
    return path, reference_messages(path)


@pytest.fixture(scope="module")
def session(tmp_path_factory) -> tuple[Path, Counter]:
    """10 s of every kind of channel in chunks of about 8 KiB: 64 KB, 670 messages."""
    path = small_session(tmp_path_factory.mktemp("faults") / "small.mcap", seconds=10.0, chunk_size=8192)
    return path, reference_messages(path)


def damaged(tmp_path: Path, data: bytes, name: str = "damaged.mcap") -> Path:
    path = tmp_path / name
    path.write_bytes(data)
    return path


def got(path) -> Counter:
    return Counter((m.topic, m.log_time_ns, bytes(m.raw)) for m in SessionReader(path, quiet=True).messages())


def test_every_single_bit_flip_is_caught(small, tmp_path):
    path, original = small
    data = path.read_bytes()
    rng = random.Random(14)
    verdicts = Counter()
    for k in range(200):                          # spread over the whole file, header to magic
        at = k * len(data) // 200 + rng.randrange(len(data) // 200)
        flipped = bytearray(data)
        flipped[at] ^= 1 << rng.randrange(8)
        verdicts[judge(quiet_reader, damaged(tmp_path, bytes(flipped)), original)[0]] += 1
    assert verdicts == {"caught": 200}, verdicts


def test_a_flip_inside_a_chunk_is_caught_in_a_file_without_data_section_crc(small, tmp_path):
    """Sessions written before the data-section CRC (DataEnd's CRC is 0): the chunk CRCs still
    catch the flips of the messages' bytes; no flip changes a message (the metadata record is
    unprotected in such a file)."""
    path, original = small
    data = bytearray(path.read_bytes())
    at = data.rindex(DATA_END_HEAD)
    data[at + 9:at + 13] = bytes(4)
    reader = SessionReader(damaged(tmp_path, bytes(data), "old.mcap"))
    assert reader.integrity.intact and reader.integrity.data_crc == "absent"
    chunks = [(c.data_start, c.data_start + c.data_len) for c in reader._layout.chunks]
    rng = random.Random(4)
    verdicts = Counter()
    for k in range(200):
        at = rng.randrange(len(data))
        flipped = bytearray(data)
        flipped[at] ^= 1 << rng.randrange(8)
        verdict = judge(quiet_reader, damaged(tmp_path, bytes(flipped)), original)[0]
        verdicts[verdict] += 1
        assert verdict in ("caught", "harmless"), (at, verdict)
        inside = any(a <= at < b for a, b in chunks)
        verdicts["inside a chunk"] += inside
        verdicts["caught inside a chunk"] += inside and verdict == "caught"
    # (a flip of a zstd frame's header can leave what it decompresses to as it was: harmless)
    assert verdicts["inside a chunk"] > 100 and verdicts["caught inside a chunk"] >= 0.95 * verdicts["inside a chunk"]


def test_a_zstd_error_is_a_damaged_chunk_not_a_traceback(session, tmp_path):
    path, original = session
    data = bytearray(path.read_bytes())
    chunk = SessionReader(path)._layout.chunks[3]
    data[chunk.data_start:chunk.data_start + 4] = b"\0\0\0\0"       # the zstd frame's magic
    bad = damaged(tmp_path, bytes(data))
    rc, out = run_cli(["session", "info", bad])
    assert rc == 1 and "damaged: recovered" in out and "zstd" in out
    r = subprocess.run([sys.executable, "-m", "edge_cli.main", "session", "info", str(bad)], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 1 and "Traceback" not in r.stderr and len(r.stderr.splitlines()) == 1


def test_a_zeroed_4k_block_loses_its_chunk_only_and_says_so(session, tmp_path):
    path, original = session
    data = path.read_bytes()
    mid = len(data) // 2 - (len(data) // 2) % 4096
    bad = damaged(tmp_path, data[:mid] + bytes(4096) + data[mid + 4096:])
    reader = SessionReader(bad, quiet=True)
    integ = reader.integrity
    read = got(bad)
    missing = sum((original - read).values())
    assert not read - original                                # nothing altered reaches the caller
    assert integ.state == "damaged" and integ.lost_exact and integ.messages_lost == missing > 0
    assert integ.messages + missing == sum(original.values()) == integ.messages_expected
    assert 1 <= integ.chunks_lost <= 2                        # only the chunks it hit: all others read
    assert integ.chunks + integ.chunks_lost == SessionReader(path).integrity.chunks
    last = max(t for _, t, _ in original)
    assert any(t == last for _, t, _ in read)                 # read on after the damage
    assert set(integ.lost) == {"/compass/raw", "/truth/state", "/gps/nmea", "/camera/image"}
    rc, out = run_cli(["session", "info", bad])
    assert rc == 1 and f"damaged: recovered {integ.messages} of {len(list(original.elements()))}" in out
    assert "lost /compass/raw" in out
    rc, out = run_cli(["session", "info", bad, "--json"])
    assert rc == 1 and json.loads(out)["integrity"]["messages_lost"] == missing


def test_a_deleted_range_is_found_and_counted(session, tmp_path):
    path, original = session
    data = path.read_bytes()
    bad = damaged(tmp_path, data[:len(data) // 4] + data[len(data) // 2:])
    integ = SessionReader(bad, quiet=True).integrity
    read = got(bad)
    missing = sum((original - read).values())
    assert not read - original and integ.state == "damaged"
    assert integ.messages_lost == missing and integ.lost_exact          # the summary, found though moved
    assert any("bytes were deleted" in p for p in integ.problems)
    assert max(t for _, t, _ in read) == max(t for _, t, _ in original)
    spans = integ.lost["/compass/raw"]["spans"]
    assert len(spans) == 1 and spans[0][0] > min(t for _, t, _ in original)


@pytest.mark.parametrize("cut", [0.01, 0.5, 0.99])
def test_a_cut_session_says_truncated(session, tmp_path, cut):
    """A file cut short (a recording killed, a copy interrupted): the chunks before the cut are
    read, nothing after it is invented; cut inside the summary, every message is there."""
    path, original = session
    data = path.read_bytes()
    bad = damaged(tmp_path, data[:int(len(data) * cut)])
    integ = SessionReader(bad, quiet=True).integrity
    read = got(bad)
    assert integ.state == "truncated" and not read - original
    assert (sum(read.values()) == sum(original.values())) == (cut == 0.99)
    rc, out = run_cli(["session", "info", bad])
    assert rc == 1 and "truncated" in out


def not_sessions(tmp_path: Path) -> dict[str, Path]:
    files = {"empty": b"", "random": random.Random(1).randbytes(20_000),
             "nmea": b"$GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,*47\r\n" * 50,
             "magic only, torn": b"\x89MCAP"}
    out = {name: damaged(tmp_path, data, name.replace(" ", "_").replace(",", "") + ".mcap")
           for name, data in files.items()}
    onnx = sorted((ROOT / "models").glob("*.onnx"))
    if onnx:
        out["onnx"] = onnx[0]
    return out


def test_what_is_no_session_is_refused_in_one_line(tmp_path, capsys):
    files = not_sessions(tmp_path)
    assert "onnx" in files, "no ONNX model in models/"
    for name, path in files.items():
        with pytest.raises(SessionError, match="not a session"):
            SessionReader(path)
        for argv in (["session", "info", path], ["replay", path, "--quiet"]):
            rc, out = run_cli(argv)
            err = capsys.readouterr().err
            assert rc == 2 and not out, (name, argv)
            assert err.count("\n") == 1 and str(path) in err and "not a session" in err, (name, err)


def test_no_session_through_the_real_cli_has_no_traceback(tmp_path):
    for name, path in not_sessions(tmp_path).items():
        if name not in ("random", "onnx"):
            continue
        r = subprocess.run([sys.executable, "-m", "edge_cli.main", "session", "info", str(path)],
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 2 and "Traceback" not in r.stderr and r.stderr.startswith("edge: error:"), name


def rechunked(src: Path, dst: Path, chunk_size: int) -> Path:
    """The session ``src`` written again by the real writer in chunks of ``chunk_size`` bytes."""
    reader = SessionReader(src)
    with SessionWriter(dst, reader.metadata, chunk_size=chunk_size) as w:
        for m in reader.messages():
            data = m.data if not isinstance(m.data, dict) else {k: v for k, v in m.data.items() if k != "bytes"}
            w.write(m.topic, m.log_time_ns, data)
    return dst


def test_a_damaged_session_replays_what_is_intact_and_says_what_was_lost(tmp_path):
    from sim.session import generate_session

    generate_session(tmp_path / "sim.mcap", "clear", 10.0, seed=4, progress=None, camera=False)
    path = rechunked(tmp_path / "sim.mcap", tmp_path / "chunked.mcap", 8192)
    data = path.read_bytes()
    mid = len(data) // 2 - (len(data) // 2) % 4096
    bad = damaged(tmp_path, data[:mid] + bytes(4096) + data[mid + 4096:])
    r = subprocess.run([sys.executable, "-m", "edge_cli.main", "replay", str(bad), "--models", str(ROOT / "models"),
                        "--fast", "--quiet", "--json"], capture_output=True, text=True, timeout=120)
    assert "Traceback" not in r.stderr and r.returncode == 1, r.stderr[-2000:]
    report = json.loads(r.stdout)
    integ = report["session_integrity"]
    assert integ["state"] == "damaged" and integ["messages_lost"] > 0 and "/compass/raw" in integ["lost"]
    assert f"damaged: recovered {integ['messages']} of {integ['messages_expected']}" in r.stderr
    lost_s = [b - a for e in integ["lost"].values() for a, b in e["spans_s"]]
    assert 0 < max(lost_s) < 5.0
    # and it went on past the damage: 9 GPS epochs and 19 fused fixes scored where intact
    assert report["gps"]["fixes"] >= 7 and report["fused"]["position_error_m"]["n"] > 10


def test_the_session_fuzzer_finds_no_crash_hang_or_wrong_accept():
    report = fuzz(seed=14, budget_s=10.0)
    assert report.clean, report.examples
    assert report.inputs > 300


def test_a_message_its_writer_got_wrong_is_refused_by_name(tmp_path):
    """Every stored byte passed its CRC: a message that does not hold its schema's fields is the
    writer's error, refused with the file, topic and time (exit 2 in the CLI), never skipped."""
    from edge.session.channels import MissingChannel, compass_recording, truth

    path = tmp_path / "odd.mcap"
    with SessionWriter(path, {"scenario": "odd"}) as w:
        w.write("/compass/raw", 1_000, {"x": 1, "y": 2, "z": 3})
        w.write("/compass/raw", 2_000, {"x": 1, "y": "two", "z": 3})
    reader = SessionReader(path)
    assert reader.integrity.intact
    with pytest.raises(ValueError, match=r"odd.mcap: /compass/raw message at 2000 ns: 'y' is 'two'"):
        compass_recording(reader)
    with pytest.raises(MissingChannel, match="no truth channel"):
        truth(reader)
