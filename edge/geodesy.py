"""WGS84 geodesy: a local east-north-up frame around a datum, and distances.

ENU coordinates are metres from the datum: east, north, up (up along the ellipsoid
normal at the datum). Latitudes and longitudes are degrees, altitudes metres above the
WGS84 ellipsoid. All functions accept scalars or numpy arrays.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pymap3d
from pymap3d.vincenty import vdist

PAPER_EARTH_RADIUS_M = 6378.1e3
"""The earth radius the paper's Table 2 uses in its haversine distance."""


@dataclass(frozen=True)
class Datum:
    """Origin of a local ENU frame."""

    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0

    def __post_init__(self):
        if not -90.0 <= self.lat_deg <= 90.0:
            raise ValueError(f"datum latitude {self.lat_deg} out of range")
        if not -180.0 <= self.lon_deg <= 180.0:
            raise ValueError(f"datum longitude {self.lon_deg} out of range")


def geodetic_to_enu(lat_deg, lon_deg, alt_m, datum: Datum):
    """(east, north, up) metres of points relative to ``datum``."""
    return pymap3d.geodetic2enu(lat_deg, lon_deg, alt_m, datum.lat_deg, datum.lon_deg, datum.alt_m)


def enu_to_geodetic(east_m, north_m, up_m, datum: Datum):
    """(latitude, longitude, altitude) of ENU points relative to ``datum``."""
    return pymap3d.enu2geodetic(east_m, north_m, up_m, datum.lat_deg, datum.lon_deg, datum.alt_m)


def haversine_m(lat1_deg, lon1_deg, lat2_deg, lon2_deg, radius_m: float = PAPER_EARTH_RADIUS_M):
    """Great-circle distance on a sphere, by default the paper's (radius 6378.1 km)."""
    p1, p2 = np.radians(lat1_deg), np.radians(lat2_deg)
    dp = p2 - p1
    dl = np.radians(np.asarray(lon2_deg, dtype=float) - np.asarray(lon1_deg, dtype=float))
    a = np.sin(dp / 2.0) ** 2 + np.cos(p1) * np.cos(p2) * np.sin(dl / 2.0) ** 2
    d = 2.0 * radius_m * np.arcsin(np.sqrt(np.clip(a, 0.0, 1.0)))
    return d if np.ndim(d) else float(d)


def ellipsoidal_distance_m(lat1_deg, lon1_deg, lat2_deg, lon2_deg):
    """Geodesic distance on the WGS84 ellipsoid (Vincenty's inverse, via pymap3d)."""
    dist, _ = vdist(lat1_deg, lon1_deg, lat2_deg, lon2_deg)
    return dist if np.ndim(dist) else float(dist)


def bearing_deg(lat1_deg, lon1_deg, lat2_deg, lon2_deg):
    """Initial great-circle bearing from point 1 to point 2, degrees clockwise from true
    north in [0, 360)."""
    p1, p2 = np.radians(lat1_deg), np.radians(lat2_deg)
    dl = np.radians(np.asarray(lon2_deg, dtype=float) - np.asarray(lon1_deg, dtype=float))
    y = np.sin(dl) * np.cos(p2)
    x = np.cos(p1) * np.sin(p2) - np.sin(p1) * np.cos(p2) * np.cos(dl)
    b = np.mod(np.degrees(np.arctan2(y, x)), 360.0)
    return b if np.ndim(b) else float(b)
