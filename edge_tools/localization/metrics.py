"""Table 2 of the paper as pure functions: absolute errors of latitude and longitude (degrees),
of the magnetic compass (degrees, wrapped to 0..180), and the haversine distance (metres,
earth radius 6378.1 km); each summarised by mean, minimum, maximum and standard error
(sigma / sqrt(n), sigma the sample standard deviation of the absolute errors), plus the
median and the 95th percentile."""

from __future__ import annotations

import numpy as np

from edge.geodesy import PAPER_EARTH_RADIUS_M, haversine_m

STATS = ("mean", "min", "max", "se", "median", "p95")

PAPER_TABLE2 = {
    # Nilwong et al. 2019, Table 2: Faster R-CNN + FFNN, CNN, AlexNet
    "frcnn_ffnn": {"latitude_deg": {"mean": 2.4367e-4, "min": 1.0e-6, "max": 0.0011, "se": 4.0797e-5},
                   "longitude_deg": {"mean": 4.0868e-5, "min": 1.8654e-7, "max": 1.6409e-4, "se": 2.1783e-6},
                   "compass_deg": {"mean": 54.9425, "min": 0.3826, "max": 179.0098, "se": 6.0188},
                   "distance_m": {"mean": 28.4739, "min": 0.5396, "max": 176.9496, "se": 1.4299}},
    "cnn": {"latitude_deg": {"mean": 5.2166e-4, "min": 2.4417e-6, "max": 0.0021, "se": 4.0797e-5},
            "longitude_deg": {"mean": 2.7269e-4, "min": 3.4527e-7, "max": 0.0010, "se": 2.1783e-6},
            "compass_deg": {"mean": 32.0381, "min": 0.1986, "max": 152.3111, "se": 4.7458},
            "distance_m": {"mean": 70.5796, "min": 3.3217, "max": 238.2083, "se": 2.0971}},
    "alexnet": {"latitude_deg": {"mean": 3.4441e-4, "min": 2.3391e-6, "max": 0.0026, "se": 4.0797e-5},
                "longitude_deg": {"mean": 2.2187e-4, "min": 2.4863e-7, "max": 0.0013, "se": 2.1783e-6},
                "compass_deg": {"mean": 17.0498, "min": 0.0374, "max": 173.2717, "se": 4.9259},
                "distance_m": {"mean": 49.8166, "min": 3.3838, "max": 321.9153, "se": 1.5464}},
}


def compass_error_deg(estimate, reference) -> np.ndarray:
    """Absolute heading difference wrapped to [0, 180] degrees."""
    d = np.abs(np.asarray(estimate, np.float64) - np.asarray(reference, np.float64)) % 360.0
    return np.minimum(d, 360.0 - d)


def summarise(values) -> dict:
    """mean, min, max, se (sample std / sqrt(n)), median and 95th percentile of ``values``."""
    v = np.asarray(values, np.float64)
    if v.size == 0:
        return {k: float("nan") for k in STATS}
    se = float(np.std(v, ddof=1) / np.sqrt(v.size)) if v.size > 1 else 0.0
    return {"mean": float(v.mean()), "min": float(v.min()), "max": float(v.max()), "se": se,
            "median": float(np.median(v)), "p95": float(np.percentile(v, 95))}


def table2_errors(lat, lon, compass, ref_lat, ref_lon, ref_compass) -> dict[str, np.ndarray]:
    """Per-image absolute errors: latitude_deg, longitude_deg, compass_deg, distance_m."""
    lat, lon = np.asarray(lat, np.float64), np.asarray(lon, np.float64)
    return {"latitude_deg": np.abs(lat - ref_lat), "longitude_deg": np.abs(lon - ref_lon),
            "compass_deg": compass_error_deg(compass, ref_compass),
            "distance_m": haversine_m(lat, lon, ref_lat, ref_lon, PAPER_EARTH_RADIUS_M)}


def table2(errors: dict[str, np.ndarray]) -> dict[str, dict]:
    return {k: summarise(v) for k, v in errors.items()}


def within_sigma(abs_error, sigma) -> float:
    """Fraction of absolute errors at most their stated one-sigma."""
    e, s = np.asarray(abs_error, np.float64), np.asarray(sigma, np.float64)
    return float(np.mean(e <= s)) if e.size else float("nan")


def calibration_factor(abs_error, sigma, target: float = 0.6827) -> float:
    """The factor k such that a fraction ``target`` of |error| <= k * sigma (on these data)."""
    ratio = np.asarray(abs_error, np.float64) / np.maximum(np.asarray(sigma, np.float64), 1e-12)
    return float(np.quantile(ratio, target)) if ratio.size else 1.0
