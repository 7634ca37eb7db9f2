"""Pictures of a compass calibration and of a replayed heading (matplotlib, PNG)."""

from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from edge.angles import unwrap_deg  # noqa: E402
from edge.compass.calibration import CompassCalibration  # noqa: E402


def plot_calibration(raw_ga: np.ndarray, cal: CompassCalibration, path: str | os.PathLike) -> None:
    """Raw and calibrated samples in the three axis planes; a circle of the field."""
    raw_ut = np.asarray(raw_ga) * 100
    cal_ut = cal.apply(raw_ga) * 100
    fig, axes = plt.subplots(1, 3, figsize=(13, 4.5))
    ring = np.linspace(0, 2 * np.pi, 200)
    for ax, (i, j, name) in zip(axes, ((0, 1, "x-y"), (0, 2, "x-z"), (1, 2, "y-z"))):
        ax.scatter(raw_ut[:, i], raw_ut[:, j], s=2, alpha=0.4, label="raw")
        ax.scatter(cal_ut[:, i], cal_ut[:, j], s=2, alpha=0.4, label="calibrated")
        r = cal.field_ga * 100
        ax.plot(r * np.cos(ring), r * np.sin(ring), "k--", lw=0.8, label=f"{r:.1f} uT")
        ax.set_aspect("equal")
        ax.set_title(f"{name} plane (uT)")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8, markerscale=4)
    fig.suptitle(
        f"{cal.method} fit of {cal.samples} samples ({cal.rejected} rejected): offset "
        f"{np.round(cal.offset_ga * 100, 1)} uT, residual {cal.residual_rms * 100:.1f}%, "
        f"coverage {cal.coverage * 100:.0f}%"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_heading(t_s: np.ndarray, heading_deg: np.ndarray, field_ut: np.ndarray, title: str,
                 path: str | os.PathLike) -> None:
    """Unwrapped heading and field strength over time."""
    t = np.asarray(t_s) - t_s[0]
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(10, 6), sharex=True, height_ratios=(3, 1))
    a1.plot(t, unwrap_deg(heading_deg), lw=1)
    a1.set_ylabel("heading, unwrapped (deg)")
    a1.grid(alpha=0.3)
    a1.set_title(title)
    a2.plot(t, np.linalg.norm(field_ut, axis=1), lw=1, color="tab:orange")
    a2.set_ylabel("|B| (uT)")
    a2.set_xlabel("time (s)")
    a2.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
