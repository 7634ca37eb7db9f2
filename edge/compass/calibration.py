"""Hard- and soft-iron calibration of a magnetometer by an ellipsoid fit.

Model: the raw field ``m`` (gauss, chip axes) lies on an ellipsoid; the calibrated field

    c = W @ (m - offset)

lies on a sphere whose radius is the local field strength. ``offset`` is the hard-iron
bias, ``W`` the symmetric soft-iron correction, scaled so that the sphere's radius is
the geometric mean of the ellipsoid's radii (calibration keeps gauss as the unit).

A sphere recording (the board turned through all orientations) fits the full ellipsoid.
A rotation recording (the board turned about one axis) only constrains the plane of
rotation: there an ellipse is fitted in that plane, the scale across it is left at 1
and the offset across it at 0 (it is unobservable). Both reject outliers (samples more
than 4 robust standard deviations off the fitted surface) and report their quality.
"""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass, field

import numpy as np

from ..jsonfile import JsonFile
from .mounting import DEFAULT_ORIENTATION, parse_orientation

PLANAR_RATIO = 0.02
"""Smallest over largest variance of the raw samples below which a recording counts as
planar (a rotation about one axis, not a sphere)."""


class CalibrationError(ValueError):
    pass


@dataclass
class CompassCalibration(JsonFile):
    offset_ga: np.ndarray
    soft_iron: np.ndarray
    field_ga: float
    method: str
    residual_rms: float
    samples: int
    rejected: int
    coverage: float
    orientation: str = DEFAULT_ORIENTATION
    source: str | None = None
    created_utc: str = field(
        default_factory=lambda: dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds")
    )

    @property
    def mounting(self) -> np.ndarray:
        return parse_orientation(self.orientation)

    def apply(self, raw_ga) -> np.ndarray:
        """Calibrated field (gauss, chip axes) for raw samples of shape (3,) or (n, 3)."""
        raw = np.asarray(raw_ga, dtype=float)
        return (raw - self.offset_ga) @ self.soft_iron.T

    def to_json(self) -> dict:
        return {
            "model": "calibrated = soft_iron @ (raw - offset); gauss, chip axes",
            "offset_ga": [float(v) for v in self.offset_ga],
            "soft_iron": [[float(v) for v in row] for row in self.soft_iron],
            "field_ga": self.field_ga,
            "field_ut": self.field_ga * 100.0,
            "method": self.method,
            "residual_rms": self.residual_rms,
            "samples": self.samples,
            "rejected": self.rejected,
            "coverage": self.coverage,
            "orientation": self.orientation,
            "source": self.source,
            "created_utc": self.created_utc,
        }

    @classmethod
    def from_json(cls, data: dict) -> "CompassCalibration":
        try:
            cal = cls(
                offset_ga=np.array(data["offset_ga"], dtype=float),
                soft_iron=np.array(data["soft_iron"], dtype=float),
                field_ga=float(data["field_ga"]),
                method=data["method"],
                residual_rms=float(data["residual_rms"]),
                samples=int(data["samples"]),
                rejected=int(data.get("rejected", 0)),
                coverage=float(data["coverage"]),
                orientation=data.get("orientation", DEFAULT_ORIENTATION),
                source=data.get("source"),
                created_utc=data.get("created_utc", ""),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise CalibrationError(f"not a compass calibration: {exc}") from None
        if cal.offset_ga.shape != (3,) or cal.soft_iron.shape != (3, 3):
            raise CalibrationError("calibration offset must be 3 values and soft_iron 3x3")
        parse_orientation(cal.orientation)
        return cal


def identity_calibration(orientation: str = DEFAULT_ORIENTATION) -> CompassCalibration:
    """No correction: what an uncalibrated compass uses."""
    return CompassCalibration(np.zeros(3), np.eye(3), float("nan"), "none", float("nan"), 0, 0, 0.0, orientation)


def _sphere_directions(n: int = 32) -> np.ndarray:
    """Roughly uniform unit vectors (a Fibonacci lattice)."""
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    phi = np.pi * (1 + 5**0.5) * i
    r = np.sqrt(1 - z * z)
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


def direction_coverage(calibrated: np.ndarray, within_deg: float = 30.0) -> float:
    """Fraction of 32 evenly spread directions with a sample within ``within_deg``."""
    unit = calibrated / np.linalg.norm(calibrated, axis=1, keepdims=True)
    cos_limit = np.cos(np.radians(within_deg))
    hits = (unit @ _sphere_directions().T) >= cos_limit
    return float(hits.any(axis=0).mean())


def _symmetric_sqrt(m: np.ndarray) -> np.ndarray:
    w, v = np.linalg.eigh(m)
    return v @ np.diag(np.sqrt(w)) @ v.T


def _fit_ellipsoid(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares quadric x'Ax + 2p'x = 1 through the points; returns (offset,
    soft_iron) mapping the ellipsoid to a sphere of the radii's geometric mean."""
    mean = points.mean(axis=0)  # centred, so that the surface never passes the origin
    x, y, z = (points - mean).T
    design = np.column_stack([x * x, y * y, z * z, 2 * x * y, 2 * x * z, 2 * y * z, 2 * x, 2 * y, 2 * z])
    v, *_ = np.linalg.lstsq(design, np.ones(len(points)), rcond=None)
    a = np.array([[v[0], v[3], v[4]], [v[3], v[1], v[5]], [v[4], v[5], v[2]]])
    try:
        center = -np.linalg.solve(a, v[6:9])
    except np.linalg.LinAlgError:
        raise CalibrationError("ellipsoid fit is singular: the recording covers too few orientations") from None
    m = a / (1.0 + center @ a @ center)
    eig = np.linalg.eigvalsh(m)
    if np.any(eig <= 0):
        raise CalibrationError("the samples do not lie on an ellipsoid (not enough orientations?)")
    radius = float(np.prod(eig) ** (-1.0 / 6.0))  # geometric mean of the three radii
    return mean + center, radius * _symmetric_sqrt(m)


def _fit_ellipse_in_plane(points: np.ndarray, basis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """An ellipse in the plane of the first two columns of ``basis``; returns 3-D
    (offset, soft_iron): in-plane correction to a circle of the radii's geometric
    mean, identity across the plane, no offset across it (unobservable)."""
    plane = basis[:, :2]
    mean = points.mean(axis=0)
    u, v = ((points - mean) @ plane).T
    design = np.column_stack([u * u, 2 * u * v, v * v, 2 * u, 2 * v])
    coef, *_ = np.linalg.lstsq(design, np.ones(len(points)), rcond=None)
    a = np.array([[coef[0], coef[1]], [coef[1], coef[2]]])
    try:
        center = -np.linalg.solve(a, coef[3:5])
    except np.linalg.LinAlgError:
        raise CalibrationError("ellipse fit is singular") from None
    m = a / (1.0 + center @ a @ center)
    eig = np.linalg.eigvalsh(m)
    if np.any(eig <= 0):
        raise CalibrationError("the samples do not lie on an ellipse")
    local = np.eye(3)
    local[:2, :2] = float(np.prod(eig) ** -0.25) * _symmetric_sqrt(m)
    offset = mean + plane @ center
    offset -= basis[:, 2] * (offset @ basis[:, 2])
    return offset, basis @ local @ basis.T


def fit_calibration(
    raw_ga,
    orientation: str = DEFAULT_ORIENTATION,
    source: str | None = None,
    min_samples: int = 50,
) -> CompassCalibration:
    """Fit hard- and soft-iron calibration to raw samples (n, 3), gauss, chip axes."""
    parse_orientation(orientation)
    points = np.asarray(raw_ga, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3:
        raise CalibrationError("samples must have shape (n, 3)")
    points = points[np.all(np.isfinite(points), axis=1)]
    if len(points) < min_samples:
        raise CalibrationError(f"need at least {min_samples} samples, got {len(points)}")
    variances, basis = np.linalg.eigh(np.cov((points - points.mean(axis=0)).T))
    variances, basis = variances[::-1], basis[:, ::-1]  # largest variance first
    spread = np.sqrt(variances[0])
    if variances[1] / variances[0] < PLANAR_RATIO or spread < 0.05 * np.linalg.norm(points.mean(axis=0)):
        raise CalibrationError("the samples barely move: turn the board through full circles")
    planar = variances[2] / variances[0] < PLANAR_RATIO
    # Radii are measured in the plane of rotation for a planar recording.
    measured = basis[:, :2] if planar else np.eye(3)

    keep = np.ones(len(points), dtype=bool)
    for _ in range(4):  # fit, drop outliers, refit
        if planar:
            offset, soft_iron = _fit_ellipse_in_plane(points[keep], basis)
        else:
            offset, soft_iron = _fit_ellipsoid(points[keep])
        radius = np.linalg.norm((points - offset) @ soft_iron.T @ measured, axis=1)
        resid = radius / np.median(radius[keep]) - 1.0
        spread = 1.4826 * np.median(np.abs(resid[keep]))
        new_keep = np.abs(resid) <= max(4.0 * spread, 1e-6)
        if np.array_equal(new_keep, keep) or new_keep.sum() < min_samples:
            break
        keep = new_keep

    calibrated = (points[keep] - offset) @ soft_iron.T
    norms = np.linalg.norm(calibrated @ measured, axis=1)
    field_ga = float(np.mean(norms))
    return CompassCalibration(
        offset_ga=offset,
        soft_iron=soft_iron,
        field_ga=field_ga,
        method="planar" if planar else "ellipsoid",
        residual_rms=float(np.sqrt(np.mean((norms / field_ga - 1.0) ** 2))),
        samples=int(keep.sum()),
        rejected=int((~keep).sum()),
        coverage=direction_coverage(calibrated),
        orientation=orientation,
        source=source,
    )
