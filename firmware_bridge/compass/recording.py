"""Raw magnetometer recordings as CSV: ``t_s,x_counts,y_counts,z_counts``.

The format of ../shared/data/compass/hmc5883l: ``#`` comment lines (one of which may
name the gain, e.g. "gain 1090 LSB/gauss"), a header row, then one row per sample with
time in seconds and signed raw counts in the chip's x, y, z axes.

Every row is checked, and a file with one bad row is refused whole
(:class:`RecordingError`, a ``ValueError``, naming ``file:line``; the CLI turns it into one
line and exit 2): a wrong number of fields, a time that is not a finite number, time going
backwards (equal times are kept), a gap of more than ``MAX_GAP_S`` between rows or a span of
more than ``MAX_SPAN_S`` (a replay would take as long), counts that are not whole numbers
or that the chip cannot give at the gain (an HMC5883L gain: -2048..2047 or its overflow code
-4096; a QMC5883L gain: -32768..32767), and a gain that is not one of those chips' gains.
Trailing all-zero rows (padding of some converted recordings) are dropped and said so in
``comments``.
"""

from __future__ import annotations

import csv
import math
import os
import re
from dataclasses import dataclass

import numpy as np

from .hmc5883l import COUNT_RANGE as HMC_RANGE
from .hmc5883l import GAINS as HMC_GAINS
from .hmc5883l import OVERFLOW as HMC_OVERFLOW
from .qmc5883l import RANGES as QMC_RANGES

DEFAULT_LSB_PER_GAUSS = 1090.0  # HMC5883L default gain (configuration B 0x20)
COLUMNS = ("t_s", "x_counts", "y_counts", "z_counts")
MAX_GAP_S = 10.0            # between consecutive rows (the real recordings: at most 0.52 s)
MAX_SPAN_S = 86400.0        # first to last row (the longest real recording: 655 s)
_GAIN = re.compile(r"gain\s+(\S+)\s*LSB/gauss", re.IGNORECASE)
_HMC_LSB = {float(lsb) for _, lsb in HMC_GAINS}
_QMC_LSB = {float(lsb) for _, lsb in QMC_RANGES}


class RecordingError(ValueError):
    """A counts CSV that is refused: ``file:line: reason``."""


@dataclass(frozen=True)
class CountsRecording:
    t_s: np.ndarray  # (n,) seconds
    counts: np.ndarray  # (n, 3) raw counts, chip axes
    lsb_per_gauss: float
    comments: tuple[str, ...] = ()

    @property
    def gauss(self) -> np.ndarray:
        return self.counts / self.lsb_per_gauss

    def __len__(self) -> int:
        return len(self.t_s)


def count_limits(lsb_per_gauss: float) -> tuple[int, int, tuple[int, ...]]:
    """(lowest, highest, extra codes allowed) of the counts a chip gives at this gain (an
    HMC5883L gain: its ADC's range and overflow code; otherwise the QMC5883L's int16)."""
    if lsb_per_gauss in _HMC_LSB:
        return HMC_RANGE[0], HMC_RANGE[1], (HMC_OVERFLOW,)
    return -32768, 32767, ()


def check_gain(lsb_per_gauss: float, where: str) -> float:
    """The gain as a float if it is one of the HMC5883L's or QMC5883L's, else RecordingError."""
    gain = float(lsb_per_gauss)
    if gain not in _HMC_LSB | _QMC_LSB:
        raise RecordingError(f"{where}: gain {lsb_per_gauss!r} LSB/gauss is not one of the HMC5883L's "
                             f"({', '.join(f'{g:g}' for g in sorted(_HMC_LSB))}) or the QMC5883L's "
                             f"({', '.join(f'{g:g}' for g in sorted(_QMC_LSB))})")
    return gain


def _lines(path) -> list[tuple[int, str]]:
    """(line number, text) of every line, refusing what is not text."""
    with open(path, "rb") as handle:
        data = handle.read()
    out = []
    for number, raw in enumerate(data.splitlines(), 1):
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError:
            raise RecordingError(f"{path}:{number}: not text (bytes that are not UTF-8)") from None
        if "\0" in text:
            raise RecordingError(f"{path}:{number}: not text (a NUL byte)")
        out.append((number, text))
    return out


def _fields(path, number: int, text: str) -> list[str]:
    if '"' not in text:
        return text.split(",")
    try:
        return next(csv.reader([text]))
    except (csv.Error, StopIteration) as exc:
        raise RecordingError(f"{path}:{number}: not a CSV row ({exc})") from None


def _row(path, number: int, fields: list[str], index: list[int], width: int,
         limits: tuple[int, int, tuple[int, ...]]) -> tuple[float, int, int, int]:
    if len(fields) != width:
        raise RecordingError(f"{path}:{number}: {len(fields)} fields where the header has {width}")
    t_text = fields[index[0]]
    try:
        t = float(t_text)
    except ValueError:
        raise RecordingError(f"{path}:{number}: t_s {t_text[:40]!r} is not a number") from None
    if not math.isfinite(t):
        raise RecordingError(f"{path}:{number}: t_s {t_text[:40]!r} is not a finite time")
    lo, hi, codes = limits
    counts = []
    for name, i in zip(COLUMNS[1:], index[1:]):
        try:
            c = int(fields[i])
        except ValueError:
            raise RecordingError(f"{path}:{number}: {name} {fields[i][:40]!r} is not a whole number of counts") \
                from None
        if not (lo <= c <= hi or c in codes):
            raise RecordingError(f"{path}:{number}: {name} {fields[i].strip()[:40]} is outside the chip's {lo}..{hi}")
        counts.append(c)
    return (t, *counts)


def _fast_rows(rows, index, width, limits) -> tuple[np.ndarray, np.ndarray] | None:
    """(times, counts) of every row converted at once where all are good (the common case),
    else None."""
    if any(len(fields) != width for _, fields in rows):
        return None
    try:
        t = np.array([fields[index[0]] for _, fields in rows]).astype(float)
        c = np.array([[fields[i] for i in index[1:]] for _, fields in rows]).astype(np.int64)
    except (ValueError, OverflowError):
        return None
    lo, hi, codes = limits
    if not np.all(np.isfinite(t)) or not np.all(((c >= lo) & (c <= hi)) | np.isin(c, codes)):
        return None
    return t, c


def load_counts_csv(path: str | os.PathLike, lsb_per_gauss: float | None = None) -> CountsRecording:
    """Read a counts CSV (checked as the module says). The gain comes from ``lsb_per_gauss``,
    else from a comment, else the HMC5883L default of 1090 LSB/gauss."""
    comments: list[tuple[int, str]] = []
    header: list[str] | None = None
    rows: list[tuple[int, list[str]]] = []
    for number, text in _lines(path):
        if text.startswith("#"):
            comments.append((number, text[1:].strip()))
        elif not text.strip():
            continue
        elif header is None:
            header = [h.strip() for h in _fields(path, number, text)]
        else:
            rows.append((number, _fields(path, number, text)))
    if header is None or not set(COLUMNS) <= set(header):
        raise RecordingError(f"{path}: expected columns {list(COLUMNS)}, found {header}")
    if lsb_per_gauss is None:
        found = next(((n, m) for n, c in comments if (m := _GAIN.search(c))), None)
        if found is None:
            lsb_per_gauss = DEFAULT_LSB_PER_GAUSS
        else:
            try:
                lsb_per_gauss = float(found[1].group(1))
            except ValueError:
                raise RecordingError(f"{path}:{found[0]}: gain {found[1].group(1)!r} is not a number") from None
            lsb_per_gauss = check_gain(lsb_per_gauss, f"{path}:{found[0]}")
    gain = check_gain(lsb_per_gauss, str(path))
    limits = count_limits(gain)
    index = [header.index(c) for c in COLUMNS]
    if not rows:
        raise RecordingError(f"{path}: no samples")
    fast = _fast_rows(rows, index, len(header), limits)
    if fast is None:                     # some row is bad: find it and say which
        data = [_row(path, number, fields, index, len(header), limits) for number, fields in rows]
        fast = np.array([d[0] for d in data]), np.array([d[1:] for d in data], dtype=np.int64)
    t, counts = fast
    numbers = np.array([number for number, _ in rows])
    # Some converted recordings end in rows of zeros (padding): drop them, nothing else.
    zero = (t == 0.0) & np.all(counts == 0, axis=1)
    end = len(t)
    while end > 1 and zero[end - 1]:
        end -= 1
    notes = [c for _, c in comments]
    if end < len(t):
        notes.append(f"{len(t) - end} trailing all-zero rows dropped")
        t, counts, numbers = t[:end], counts[:end], numbers[:end]
    step = np.diff(t)
    if np.any(step < 0):
        i = int(np.argmax(step < 0))
        raise RecordingError(f"{path}:{numbers[i + 1]}: time goes backwards ({t[i + 1]:g} s after {t[i]:g} s on "
                             f"line {numbers[i]})")
    if np.any(step > MAX_GAP_S):
        i = int(np.argmax(step > MAX_GAP_S))
        raise RecordingError(f"{path}:{numbers[i + 1]}: a gap of {step[i]:g} s between rows (at most {MAX_GAP_S:g} s)")
    if t[-1] - t[0] > MAX_SPAN_S:
        raise RecordingError(f"{path}:{numbers[-1]}: the recording spans {t[-1] - t[0]:g} s (at most {MAX_SPAN_S:g} s)")
    return CountsRecording(t, counts.astype(int), gain, tuple(notes))


def save_counts_csv(path: str | os.PathLike, recording: CountsRecording) -> None:
    """Write a counts CSV that ``load_counts_csv`` reads back exactly."""
    with open(path, "w", newline="") as handle:
        comments = [c for c in recording.comments if not _GAIN.search(c)]
        handle.write(f"# raw magnetometer counts, gain {recording.lsb_per_gauss:g} LSB/gauss\n")
        for comment in comments:
            handle.write(f"# {comment}\n")
        writer = csv.writer(handle)
        writer.writerow(list(COLUMNS))
        for t, (x, y, z) in zip(recording.t_s, recording.counts):
            writer.writerow([f"{t:.6f}", int(x), int(y), int(z)])
