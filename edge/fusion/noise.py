"""Measurement noise in and uncertainty out, as pure functions.

In: a GPS fix's horizontal sigma (m) from its GST sigmas where the receiver sends them,
else HDOP times a configured range error (UERE). Out: what NMEA says about the fused fix:
GST's error ellipse (semi-major, semi-minor, orientation degrees clockwise from true north)
and per-axis sigmas, and an HDOP that stands for the same horizontal error at that UERE.
"""

from __future__ import annotations

import math

import numpy as np

MIN_SIGMA_M = 0.5


def gps_sigma_m(gst_lat_sigma_m: float | None = None, gst_lon_sigma_m: float | None = None,
                hdop: float | None = None, *, uere_m: float) -> float | None:
    """Per-axis horizontal sigma (m) of a fix: sqrt of the mean of GST's two variances,
    else HDOP x UERE / sqrt(2) (HDOP scales the horizontal radial error); at least 0.5 m;
    None when the receiver says neither."""
    if gst_lat_sigma_m is not None and gst_lon_sigma_m is not None:
        s = math.sqrt(0.5 * (gst_lat_sigma_m ** 2 + gst_lon_sigma_m ** 2))
    elif hdop is not None:
        s = hdop * uere_m / math.sqrt(2.0)
    else:
        return None
    return max(s, MIN_SIGMA_M)


def error_ellipse(cov_en: np.ndarray) -> tuple[float, float, float]:
    """(semi-major m, semi-minor m, orientation of the major axis in degrees clockwise from
    north, in [0, 180)) of a 2x2 east-north covariance, one sigma."""
    c = 0.5 * (np.asarray(cov_en, float) + np.asarray(cov_en, float).T)
    vals, vecs = np.linalg.eigh(c)
    major = vecs[:, 1]                              # the largest eigenvalue's direction (east, north)
    orient = math.degrees(math.atan2(major[0], major[1])) % 180.0
    return math.sqrt(max(vals[1], 0.0)), math.sqrt(max(vals[0], 0.0)), orient


def hdop_for(cov_en: np.ndarray, uere_m: float) -> float:
    """The HDOP a receiver with range error ``uere_m`` would report for this covariance
    (the inverse of :func:`gps_sigma_m`'s HDOP branch: radial sigma / UERE)."""
    return math.sqrt(max(float(np.trace(cov_en)), 0.0)) / uere_m
