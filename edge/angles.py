"""Angles in degrees: wrapping, differences, unwrapping, circular statistics.

Headings and courses are degrees clockwise from north; these functions do not care
whether north is true or magnetic, only that both arguments share it.
"""

from __future__ import annotations

import numpy as np


def wrap_360(deg):
    """Into [0, 360)."""
    if isinstance(deg, (float, int)):   # a scalar: Python's % is numpy's mod, bit for bit, 20x faster
        out = float(deg) % 360.0
        return 0.0 if out >= 360.0 else out
    out = np.mod(np.asarray(deg, dtype=float), 360.0)
    out = np.where(out >= 360.0, 0.0, out)  # np.mod(-1e-17, 360) rounds to 360.0
    return out if np.ndim(out) else float(out)


def wrap_180(deg):
    """Into [-180, 180)."""
    if isinstance(deg, (float, int)):
        out = (float(deg) + 180.0) % 360.0 - 180.0
        return out - 360.0 if out >= 180.0 else out
    out = np.mod(np.asarray(deg, dtype=float) + 180.0, 360.0) - 180.0
    out = np.where(out >= 180.0, out - 360.0, out)
    return out if np.ndim(out) else float(out)


def angle_diff(a, b):
    """Signed smallest rotation from ``b`` to ``a``, in [-180, 180)."""
    return wrap_180(np.asarray(a, dtype=float) - np.asarray(b, dtype=float))


def abs_angle_error(a, b):
    """Absolute heading error in [0, 180], as the paper's Table 2 should wrap it."""
    return np.abs(angle_diff(a, b))


def unwrap_deg(deg):
    """Continuous angle sequence (no jumps of more than 180 degrees between samples)."""
    return np.degrees(np.unwrap(np.radians(np.asarray(deg, dtype=float))))


def circular_mean_deg(deg) -> float:
    rad = np.radians(np.asarray(deg, dtype=float))
    return float(wrap_360(np.degrees(np.arctan2(np.sin(rad).mean(), np.cos(rad).mean()))))


def circular_std_deg(deg) -> float:
    """sqrt(-2 ln R), in degrees: the standard deviation for concentrated data."""
    rad = np.radians(np.asarray(deg, dtype=float))
    r = np.hypot(np.sin(rad).mean(), np.cos(rad).mean())
    return float(np.degrees(np.sqrt(-2.0 * np.log(min(max(r, 1e-300), 1.0)))))


# -- declination: the one rule (east positive; about -7.6 degrees at Koganei, Tokyo) --------
def true_from_magnetic_deg(magnetic_deg, declination_deg: float):
    """True heading = magnetic heading + declination (east positive), in [0, 360)."""
    return wrap_360(np.asarray(magnetic_deg, dtype=float) + declination_deg)


def magnetic_from_true_deg(true_deg, declination_deg: float):
    """Magnetic heading = true heading - declination (east positive), in [0, 360)."""
    return wrap_360(np.asarray(true_deg, dtype=float) - declination_deg)
