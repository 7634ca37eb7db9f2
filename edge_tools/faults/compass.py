"""Seeded fuzzing of the compass counts CSV reader (:func:`firmware_bridge.compass.recording.load_counts_csv`).

Inputs: a valid recording (the earth's field on a turning robot through the HMC5883L's gain, or
at a QMC5883L gain; sometimes with trailing all-zero padding rows) as CSV text, then one to
three mutations: fields dropped, added or emptied; absurd numbers (1e30, 1e400, 32767, -4096
where it is no code, 2048, 10^30 as digits); inf and nan in every spelling; non-numbers; a time
moved backwards or far ahead; gain comments of 0, -5, nan, 1e30 or another chip's; the header
dropped or doubled; binary junk, NUL bytes, bytes that are not UTF-8; truncation at a random
byte. What the reader accepts is also replayed through the HMC5883L emulator and the real
driver (``edge compass replay``'s path).

- crash: any exception other than ``RecordingError`` (the documented refusal, a ``ValueError``)
  from the reader, or any exception from the replay of what it accepted;
- hang: one input over :data:`HANG_S` seconds, read and replay together (measured);
- wrong accept: a recording returned with a non-finite time, time going backwards, a gap over
  ``MAX_GAP_S``, counts outside the chip's range at its gain, a gain no chip has, no samples,
  or a replay giving a non-finite field or heading.

``scripts/fault_suite.py --fuzz-s 60`` runs it longer, with the other fuzzers.
"""

from __future__ import annotations

import math
import random
import tempfile
import time
from pathlib import Path

import numpy as np

from edge.compass.replay import replay_recording
from firmware_bridge.compass.emulator import EarthFieldModel
from firmware_bridge.compass.recording import (
    MAX_GAP_S,
    CountsRecording,
    RecordingError,
    check_gain,
    count_limits,
    load_counts_csv,
    save_counts_csv,
)

from .report import FuzzReport

HANG_S = 2.0
ROWS = 120                       # samples of the base recording (1.6 s at 75 Hz)
ABSURD = ("1e30", "-1e30", "1e400", "-1e400", "1e-320", "32767", "-32768", "-4096", "2048", "-2049", "4096",
          "1" + "0" * 30, "-" + "9" * 400, "99999", "0", "-0", "+5", "1.5", "0x10", "1_000", "٣")
NON_FINITE = ("inf", "-inf", "+inf", "Infinity", "-Infinity", "nan", "NaN", "-nan", "INF", "nAn")
NON_NUMBERS = ("", " ", "abc", "--1", "1-", "1e", "e5", ".", "-", "+", '"12"', "'5'", "None", "true", "1 2",
               "½", "\t", "12abc")
GAINS = ("0", "-5", "nan", "inf", "1e30", "1090", "3000", "12000", "1091", "0.0001", "abc", "")
JUNK = (b"\x00", b"\xff\xfe", b"\x80\x81", b"\r", b"\n", b",", b'"', b"\x1b[2J", bytes(range(256)),
        "é".encode(), b"\xef\xbb\xbf", b"#", b"\n\n\n")


def base_csv(rng: random.Random) -> str:
    """A valid recording as CSV text: HMC5883L counts at 1090 LSB/gauss, or a QMC5883L's."""
    gain = rng.choice((1090.0, 1090.0, 660.0, 3000.0, 12000.0))
    model = EarthFieldModel(lambda t: (40.0 * t) % 360.0, noise_ga=0.002, seed=rng.randrange(1000))
    t = np.arange(ROWS) / 75.0 + rng.choice((0.0, 0.013, 1000.0))
    counts = np.rint(np.array([model.field_at(x) for x in t]) * gain).astype(int)
    if rng.random() < 0.2:
        t = np.concatenate([t, np.zeros(3)])
        counts = np.concatenate([counts, np.zeros((3, 3), int)])
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "base.csv"
        save_counts_csv(path, CountsRecording(t, counts, gain))
        return path.read_text()


def _data_lines(lines: list[str]) -> list[int]:
    return [i for i, line in enumerate(lines) if line and not line.startswith("#") and not line.startswith("t_s")]


def mutate(text: str, rng: random.Random) -> tuple[str, bytes]:
    """One seeded mutation of a CSV: (what was done, the bytes)."""
    lines = text.split("\n")
    rows = _data_lines(lines) or [len(lines) - 1]
    i = rng.choice(rows)
    fields = lines[i].split(",")
    kind = rng.choice(("drop", "add", "empty", "absurd", "non_finite", "non_number", "time", "gain", "header",
                       "junk", "truncate", "duplicate"))
    if kind == "drop" and fields:
        del fields[rng.randrange(len(fields))]
    elif kind == "add":
        fields.insert(rng.randrange(len(fields) + 1), rng.choice(("1", "", "x", "1e30")))
    elif kind == "empty":
        fields[rng.randrange(len(fields))] = ""
    elif kind in ("absurd", "non_finite", "non_number"):
        pool = {"absurd": ABSURD, "non_finite": NON_FINITE, "non_number": NON_NUMBERS}[kind]
        fields[rng.randrange(len(fields))] = rng.choice(pool)
    elif kind == "time":
        try:
            previous = float(lines[max(i - 1, 0)].split(",")[0])
        except ValueError:
            previous = 0.0
        fields[0] = repr(rng.choice((previous - 1.0, previous + MAX_GAP_S * 1.5, previous + 9.0, 1e6, -1e6, 1e308,
                                      previous)))
    elif kind == "gain":
        head = [k for k, line in enumerate(lines) if line.startswith("#")]
        comment = f"# raw magnetometer counts, gain {rng.choice(GAINS)} LSB/gauss"
        if head:
            lines[head[0]] = comment
        else:
            lines.insert(0, comment)
        return f"gain comment {comment!r}", "\n".join(lines).encode()
    elif kind == "header":
        header = [k for k, line in enumerate(lines) if line.startswith("t_s")]
        if header and rng.random() < 0.5:
            del lines[header[0]]
            return "header dropped", "\n".join(lines).encode()
        lines.insert(i, "t_s,x_counts,y_counts,z_counts")
        return f"header doubled at line {i + 1}", "\n".join(lines).encode()
    elif kind == "junk":
        data = "\n".join(lines).encode()
        at = rng.randrange(len(data) + 1)
        junk = rng.choice(JUNK) if rng.random() < 0.7 else rng.randbytes(rng.choice((1, 8, 100)))
        return f"{len(junk)} junk bytes at {at}", data[:at] + junk + data[at:]
    elif kind == "truncate":
        data = "\n".join(lines).encode()
        at = rng.randrange(len(data) + 1)
        return f"truncated at byte {at}", data[:at]
    elif kind == "duplicate":
        lines.insert(i, lines[i])
        return f"line {i + 1} twice", "\n".join(lines).encode()
    lines[i] = ",".join(fields)
    return f"{kind} on line {i + 1}: {lines[i][:60]!r}", "\n".join(lines).encode()


def wrong(rec: CountsRecording) -> str | None:
    """Why an accepted recording should not have been, or None."""
    if len(rec) == 0:
        return "no samples"
    if not np.all(np.isfinite(rec.t_s)):
        return "a non-finite time"
    if np.any(np.diff(rec.t_s) < 0):
        return "time goes backwards"
    if np.any(np.diff(rec.t_s) > MAX_GAP_S):
        return "a gap over MAX_GAP_S"
    try:
        check_gain(rec.lsb_per_gauss, "accepted")
    except RecordingError:
        return f"gain {rec.lsb_per_gauss}"
    lo, hi, codes = count_limits(rec.lsb_per_gauss)
    c = np.asarray(rec.counts)
    if c.shape != (len(rec), 3) or not np.all(((c >= lo) & (c <= hi)) | np.isin(c, codes)):
        return f"counts outside {lo}..{hi}"
    if not np.all(np.isfinite(rec.gauss)):
        return "a non-finite field"
    return None


def fuzz(seed: int, budget_s: float) -> FuzzReport:
    """Mutate valid counts CSVs with ``seed`` until ``budget_s`` has passed; judge each."""
    report = FuzzReport("compass_csv", seed)
    rng = random.Random(seed)
    began = time.monotonic()
    bases = [base_csv(rng) for _ in range(4)]
    with tempfile.TemporaryDirectory() as tmp:
        target = Path(tmp) / "fuzz.csv"
        while time.monotonic() - began < budget_s:
            text = rng.choice(bases)
            what, data = mutate(text, rng)
            for _ in range(rng.choice((0, 0, 1, 2))):
                more, data = mutate(data.decode("utf-8", "replace"), rng)
                what += " then " + more
            target.write_bytes(data)
            report.inputs += 1
            t = time.monotonic()
            try:
                rec = load_counts_csv(target)
            except RecordingError:
                rec = None
            except Exception as exc:        # anything but the documented refusal: a crash
                report.fail("crashes", what, f"{type(exc).__name__}: {exc}")
                continue
            if rec is not None:
                bad = wrong(rec)
                if bad:
                    report.fail("wrong_accepts", what, bad)
                else:
                    try:
                        replay = replay_recording(rec, "hmc5883l")
                    except Exception as exc:
                        report.fail("crashes", what, f"replay: {type(exc).__name__}: {exc}")
                        continue
                    if not (np.all(np.isfinite(replay.heading_mag_deg)) and
                            all(math.isfinite(v) for r in replay.readings for v in r.gauss)):
                        report.fail("wrong_accepts", what, "the replay gave a non-finite heading or field")
            if time.monotonic() - t > HANG_S:
                report.fail("hangs", what, f"{time.monotonic() - t:.1f} s")
    report.seconds = time.monotonic() - began
    return report

