"""WGS84 geodesy: a local east-north-up frame around a datum, and distances.

ENU coordinates are metres from the datum: east, north, up (up along the ellipsoid
normal at the datum). Latitudes and longitudes are degrees, altitudes metres above the
WGS84 ellipsoid. All functions accept scalars or numpy arrays.

The loop's plane: the filter is two-dimensional, so a position is the (east, north) of the
point at the datum's altitude (:func:`geodetic_to_local`) and back again
(:func:`local_to_geodetic`), which solves for the up component that keeps that altitude. The
pair is exact at any distance from the datum: dropping the up component instead (the plane's
point lies above the ellipsoid by about d^2 / 2R) moves a fix 0.3 m at 30 km, 12 m at 100 km
and 330 m at 300 km.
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


def _wrap_lon(lon):
    w = (np.asarray(lon, float) + 180.0) % 360.0 - 180.0
    return w if np.ndim(w) else float(w)


def geodetic_to_local(lat_deg, lon_deg, datum: Datum):
    """(east, north) metres of the loop's plane: the ENU position of the point at the datum's
    altitude (the inverse of :func:`local_to_geodetic`, exactly)."""
    alt = np.full(np.shape(lat_deg), datum.alt_m) if np.ndim(lat_deg) else datum.alt_m
    e, n, _ = pymap3d.geodetic2enu(lat_deg, lon_deg, alt, datum.lat_deg, datum.lon_deg, datum.alt_m)
    return e, n


def local_to_geodetic(east_m, north_m, datum: Datum, iterations: int = 40):
    """(latitude, longitude) in degrees of a point of the loop's plane: the point whose ENU east
    and north are these and whose altitude is the datum's, the up component found by the secant
    method on the altitude error (converged to 1e-7 m; exact wherever the plane's vertical through
    the point meets the ellipsoid's near side, i.e. within a quarter of the globe). Longitudes in
    [-180, 180)."""
    e, n = np.asarray(east_m, float), np.asarray(north_m, float)
    shape = np.broadcast(e, n).shape

    def alt_error(u):
        return np.asarray(pymap3d.enu2geodetic(e, n, u, datum.lat_deg, datum.lon_deg, datum.alt_m)[2], float) \
            - datum.alt_m

    u0 = np.zeros(shape)
    f0 = alt_error(u0)
    u1 = u0 - f0
    for _ in range(iterations):
        f1 = alt_error(u1)
        if np.all(np.abs(f1) < 1e-7):
            break
        slope = np.where(np.abs(u1 - u0) > 1e-12, (f1 - f0) / np.where(u1 == u0, 1.0, u1 - u0), 1.0)
        slope = np.where(np.abs(slope) < 1e-3, 1.0, slope)
        u0, f0, u1 = u1, f1, u1 - f1 / slope
    lat, lon, _ = pymap3d.enu2geodetic(e, n, u1, datum.lat_deg, datum.lon_deg, datum.alt_m)
    if np.ndim(lat) == 0:
        return float(lat), _wrap_lon(float(lon))
    return np.asarray(lat, float), _wrap_lon(lon)


class Plane:
    """The loop's plane: the ENU frame of a datum, shared by everything that converts (the GPS
    adapter, the loop, the outputs) and chosen once: the map's, or, where the robot's first good
    fix lies farther than ``far_m`` from it (the map is of another place), that fix itself, so the
    filter works where the robot is (far from its datum the plane's north turns away from true
    north, by about the longitude difference times the sine of the latitude)."""

    def __init__(self, datum: Datum, far_m: float = 20e3):
        self.datum, self.home, self.far_m = datum, datum, far_m
        self.chosen = False

    def choose(self, lat_deg: float, lon_deg: float, alt_m: float | None) -> bool:
        """Fix the plane at the robot's first good position; whether it moved off the map's datum."""
        if self.chosen:
            return False
        self.chosen = True
        e, n = geodetic_to_local(lat_deg, lon_deg, self.home)
        if float(np.hypot(e, n)) <= self.far_m:
            return False
        self.datum = Datum(float(lat_deg), float(lon_deg), float(alt_m) if alt_m is not None and
                           np.isfinite(alt_m) else self.home.alt_m)
        return True

    @classmethod
    def of(cls, where) -> Plane:
        """``where`` itself if a plane, else a plane fixed at that datum (it never moves)."""
        return where if isinstance(where, Plane) else cls(where, far_m=float("inf"))

    @property
    def moved(self) -> bool:
        return self.datum != self.home

    def to_local(self, lat_deg, lon_deg):
        return geodetic_to_local(lat_deg, lon_deg, self.datum)

    def to_geodetic(self, east_m, north_m):
        return local_to_geodetic(east_m, north_m, self.datum)

    def to_home(self, east_m, north_m):
        """(east, north) of a point of this plane in the map's (home) plane."""
        if not self.moved:
            return east_m, north_m
        return geodetic_to_local(*local_to_geodetic(east_m, north_m, self.datum), self.home)

    def from_home(self, east_m, north_m):
        if not self.moved:
            return east_m, north_m
        return geodetic_to_local(*local_to_geodetic(east_m, north_m, self.home), self.datum)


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
