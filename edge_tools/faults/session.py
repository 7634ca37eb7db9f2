"""Fuzz the session reader: seeded damage to a small real session, each result judged.

A session is written with the real ``SessionWriter`` (small chunks, so that damage meets many
chunk boundaries), then damaged: bit flips, byte runs, truncations, insertions, deletions and
chunk-sized zeroing, alone or two at once. Each damaged file is read whole (``messages`` and
``info``) and compared with the original's messages as the mcap library itself reads them:

- crash: an exception other than ``SessionError`` (the documented refusal);
- hang: one input over ``HANG_S`` (measured; the read is not interrupted);
- wrong accept: a message returned whose bytes, topic or time were not in the original; a file
  called intact with messages missing; a count of the lost that is said to be exact and is not.

``damage_figures`` measures the issue's figures (single-bit flips caught / harmless / silent, a
zeroed 4 KiB block, a deleted byte range) on any session, for any reader class:
``python -m edge_tools.faults.session --measure SESSION.mcap``.
"""

from __future__ import annotations

import random
import tempfile
import time
from collections import Counter
from pathlib import Path

from edge.session import format as fmt
from edge.session.reader import SessionError, SessionReader
from edge.session.writer import SessionWriter

from .report import FuzzReport, fuzz_main

HANG_S = 2.0
MUTATIONS = ("flip", "run", "truncate", "insert", "delete", "zero_chunk")


def small_session(path: Path, seconds: float = 4.0, seed: int = 0, chunk_size: int = 2048) -> Path:
    """``seconds`` of every kind of channel (NMEA, compass, truth, camera frames of noise) in
    chunks of about ``chunk_size`` bytes: 4 s is about 24 KB, 270 messages in 14 chunks."""
    rng = random.Random(seed)
    with SessionWriter(path, {"scenario": "fuzz", "seed": seed, "start_utc": "2026-01-01T00:00:00+00:00"},
                       chunk_size=chunk_size) as w:
        t0 = 1_767_225_600_000_000_000
        w.write(fmt.TOPIC_COMPASS_CONFIG, t0, {"chip": "hmc5883l", "lsb_per_gauss": 1090})
        for k in range(int(seconds * 50)):
            t = t0 + k * 20_000_000
            w.compass(t, (rng.randint(-500, 500), rng.randint(-500, 500), rng.randint(-500, 500)))
            if k % 5 == 0:
                w.write(fmt.TOPIC_TRUTH_STATE, t, {"east_m": k * 0.1, "north_m": 0.0, "heading_true_deg": 90.0})
            if k % 10 == 0:
                w.nmea(t, b"$GPGGA,000000.00,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,*47\r\n")
            if k % 25 == 0:
                w.image(t, b"\xff\xd8" + rng.randbytes(600) + b"\xff\xd9")
    return path


def reference_messages(path) -> Counter:
    """(topic, log time, bytes) of every message, as the mcap library reads an intact file."""
    from mcap.reader import make_reader

    with open(path, "rb") as handle:
        return Counter((c.topic, m.log_time, bytes(m.data)) for _, c, m in make_reader(handle).iter_messages())


def mutate(data: bytes, rng: random.Random) -> tuple[str, bytes]:
    """One seeded damage of ``data``: (what was done, the damaged bytes)."""
    kind = rng.choice(MUTATIONS)
    n = len(data)
    at = rng.randrange(n)
    if kind == "flip":
        out = bytearray(data)
        out[at] ^= 1 << rng.randrange(8)
        return f"flip bit at {at}", bytes(out)
    if kind == "run":
        size = rng.choice((1, 2, 4, 8, 64, 512))
        fill = rng.choice((b"\x00", b"\xff", None))
        run = fill * size if fill else rng.randbytes(size)
        return f"{size}-byte run at {at}", data[:at] + run[:n - at] + data[at + size:]
    if kind == "truncate":
        return f"truncate at {at}", data[:at]
    if kind == "insert":
        size = rng.choice((1, 3, 16, 300))
        return f"insert {size} at {at}", data[:at] + rng.randbytes(size) + data[at:]
    if kind == "delete":
        size = rng.choice((1, 7, 100, 2000))
        return f"delete {size} at {at}", data[:at] + data[at + size:]
    size = 2048
    start = at - at % size
    return f"zero 2 KiB at {start}", data[:start] + bytes(min(size, n - start)) + data[start + size:]


def quiet_reader(path) -> SessionReader:
    return SessionReader(path, quiet=True)


def judge(open_reader, path, original: Counter) -> tuple[str, str]:
    """Read ``path`` whole with ``open_reader(path)``: ('refused'|'caught'|'harmless'|'silent'|
    'wrong', detail). Exceptions other than SessionError propagate (a crash)."""
    try:
        reader = open_reader(path)
        got = Counter((m.topic, m.log_time_ns, bytes(m.raw)) for m in reader.messages())
        reader.info()
    except SessionError as exc:
        return "refused", str(exc)
    integrity = getattr(reader, "integrity", None)
    intact = integrity.intact if integrity is not None else not reader.recovered
    foreign = got - original
    if foreign:
        return "wrong", f"{sum(foreign.values())} messages not in the original"
    missing = sum((original - got).values())
    if intact:
        return ("harmless", "") if not missing else ("silent", f"intact, {missing} messages missing")
    if integrity is not None and integrity.lost_exact and integrity.messages_lost != missing:
        return "wrong", f"says {integrity.messages_lost} lost (exact), {missing} are"
    return "caught", integrity.summary() if integrity is not None else "recovered"


def fuzz(seed: int, budget_s: float) -> FuzzReport:
    """Damage a small session with ``seed``'s mutations until ``budget_s`` has passed."""
    report = FuzzReport("session", seed)
    rng = random.Random(seed)
    began = time.monotonic()
    with tempfile.TemporaryDirectory() as tmp:
        source = small_session(Path(tmp) / "small.mcap", seed=seed)
        original, data = reference_messages(source), source.read_bytes()
        target = Path(tmp) / "damaged.mcap"
        while time.monotonic() - began < budget_s:
            what, damaged = mutate(data, rng)
            if rng.random() < 0.2:
                second, damaged = mutate(damaged, rng) if damaged else ("", damaged)
                what += " then " + second
            target.write_bytes(damaged)
            report.inputs += 1
            t = time.monotonic()
            try:
                verdict, detail = judge(quiet_reader, target, original)
            except Exception as exc:  # anything but SessionError escaping the reader: a crash
                report.fail("crashes", what, f"{type(exc).__name__}: {exc}")
                continue
            if time.monotonic() - t > HANG_S:
                report.fail("hangs", what, f"{time.monotonic() - t:.1f} s")
            if verdict in ("wrong", "silent"):
                report.fail("wrong_accepts", what, detail)
    report.seconds = time.monotonic() - began
    return report


def damage_figures(path, open_reader=quiet_reader, flips: int = 80, seed: int = 14) -> dict:
    """The issue's figures on the session at ``path``: ``flips`` single-bit flips spread over the
    file (caught, harmless, silent, refused, crashed), a zeroed 4 KiB block at the middle and
    the deletion of the second quarter (messages recovered of the original's, and the verdict)."""
    original = reference_messages(path)
    data = Path(path).read_bytes()
    rng = random.Random(seed)
    out: dict = {"file": str(path), "bytes": len(data), "messages": sum(original.values()), "flips": Counter()}
    with tempfile.TemporaryDirectory() as tmp:
        target = Path(tmp) / "damaged.mcap"

        def read(damaged: bytes) -> tuple[str, str]:
            target.write_bytes(damaged)
            try:
                return judge(open_reader, target, original)
            except Exception as exc:  # the old reader's tracebacks
                return "crashed", f"{type(exc).__name__}"

        for k in range(flips):
            at = (k * len(data)) // flips + rng.randrange(max(1, len(data) // flips))
            flipped = bytearray(data)
            flipped[at] ^= 1 << rng.randrange(8)
            out["flips"][read(bytes(flipped))[0]] += 1
        mid = len(data) // 2 - (len(data) // 2) % 4096
        for name, damaged in (("zeroed_4k", data[:mid] + bytes(4096) + data[mid + 4096:]),
                              ("deleted_quarter", data[:len(data) // 4] + data[len(data) // 2:])):
            verdict, detail = read(damaged)
            got = _count(open_reader, target)
            out[name] = {"verdict": verdict, "detail": detail, "messages_read": got}
    out["flips"] = dict(out["flips"])
    return out


def _count(open_reader, path) -> int | None:
    try:
        return sum(1 for _ in open_reader(path).messages())
    except Exception:  # refused or crashed: nothing read
        return None


def main(argv=None) -> int:
    return fuzz_main(__doc__.splitlines()[0], fuzz, argv, {"--measure": (
        {"metavar": "SESSION", "help": "measure the issue's damage figures on this session"}, damage_figures)})


if __name__ == "__main__":
    raise SystemExit(main())
