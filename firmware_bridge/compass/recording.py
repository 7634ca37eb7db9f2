"""Raw magnetometer recordings as CSV: ``t_s,x_counts,y_counts,z_counts``.

The format of ../shared/data/compass/hmc5883l: ``#`` comment lines (one of which may
name the gain, e.g. "gain 1090 LSB/gauss"), a header row, then one row per sample with
time in seconds and signed raw counts in the chip's x, y, z axes.
"""

from __future__ import annotations

import csv
import os
import re
from dataclasses import dataclass

import numpy as np

DEFAULT_LSB_PER_GAUSS = 1090.0  # HMC5883L default gain (configuration B 0x20)
_GAIN = re.compile(r"gain\s+(\d+(?:\.\d+)?)\s*LSB/gauss", re.IGNORECASE)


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


def load_counts_csv(path: str | os.PathLike, lsb_per_gauss: float | None = None) -> CountsRecording:
    """Read a counts CSV. The gain comes from ``lsb_per_gauss``, else from a comment,
    else the HMC5883L default of 1090 LSB/gauss."""
    comments, rows = [], []
    with open(path, newline="") as handle:
        for line in handle:
            if line.startswith("#"):
                comments.append(line[1:].strip())
            elif line.strip():
                rows.append(line)
    reader = csv.DictReader(rows)
    needed = {"t_s", "x_counts", "y_counts", "z_counts"}
    if reader.fieldnames is None or not needed <= set(reader.fieldnames):
        raise ValueError(f"{path}: expected columns {sorted(needed)}, found {reader.fieldnames}")
    data = [(float(r["t_s"]), int(r["x_counts"]), int(r["y_counts"]), int(r["z_counts"])) for r in reader]
    if not data:
        raise ValueError(f"{path}: no samples")
    array = np.array(data, dtype=float)
    # Some converted recordings end in rows of zeros (padding): drop them, nothing else.
    padding = np.all(array == 0.0, axis=1)
    end = len(array)
    while end > 1 and padding[end - 1]:
        end -= 1
    if end < len(array):
        comments.append(f"{len(array) - end} trailing all-zero rows dropped")
        array = array[:end]
    if lsb_per_gauss is None:
        found = next((m for c in comments if (m := _GAIN.search(c))), None)
        lsb_per_gauss = float(found.group(1)) if found else DEFAULT_LSB_PER_GAUSS
    if np.any(np.diff(array[:, 0]) < 0):
        raise ValueError(f"{path}: time goes backwards")
    return CountsRecording(array[:, 0], array[:, 1:].astype(int), float(lsb_per_gauss), tuple(comments))


def save_counts_csv(path: str | os.PathLike, recording: CountsRecording) -> None:
    """Write a counts CSV that ``load_counts_csv`` reads back exactly."""
    with open(path, "w", newline="") as handle:
        comments = [c for c in recording.comments if not _GAIN.search(c)]
        handle.write(f"# raw magnetometer counts, gain {recording.lsb_per_gauss:g} LSB/gauss\n")
        for comment in comments:
            handle.write(f"# {comment}\n")
        writer = csv.writer(handle)
        writer.writerow(["t_s", "x_counts", "y_counts", "z_counts"])
        for t, (x, y, z) in zip(recording.t_s, recording.counts):
            writer.writerow([f"{t:.6f}", int(x), int(y), int(z)])
