"""The GPS adapter: a receiver's epoch (or its GGA, taken as it arrives) to the filter's frame,
as robot_localization's navsat_transform does: WGS84 to ENU of the map's datum, the stated
sigma (GST, else HDOP x UERE), the split of that sigma into the filter's bias state and the
fix's own white noise, speed and course while moving, the speed alone when slow, and the
receiver's indicators for the health monitor.

Time of validity, the one rule: an epoch describes the instant its first sentence left the
receiver, ``gps.latency_s`` before that sentence arrived (``GpsFix.t_mono``, the loop's clock).

A second line of defence behind the NMEA reader's range checks: a fix claiming a position whose
numbers the filter cannot use (half a position, a non-finite or impossible coordinate, altitude,
sigma, HDOP or quality) is refused: its reading has no position, its epoch tells the health
monitor "no fix", and the refusal is counted by reason in ``GpsAdapter.refused``. A non-finite
or impossible speed or course only loses the motion (counted too). Nothing non-finite reaches
the conversion to ENU or the filter.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass

import numpy as np

from firmware_bridge.nmea.fix import GpsFix

from ..fusion.gps_health import GpsEpoch
from ..fusion.measurements import Measurement, Model
from ..fusion.noise import gps_sigma_m
from ..geodesy import Datum, Plane


def time_of_validity(fix: GpsFix, t_arrival: float, latency_s: float) -> float:
    """When the fix was true (s, loop clock): its first sentence's arrival (else the epoch's),
    less the receiver's latency."""
    return (fix.t_mono if fix.t_mono is not None else t_arrival) - latency_s


def fix_from_gga(gga) -> GpsFix:
    """A GGA sentence as an epoch of its own (position and indicators, no velocity)."""
    return GpsFix(time_of_day=gga.time, lat_deg=gga.lat_deg, lon_deg=gga.lon_deg, alt_msl_m=gga.alt_msl_m,
                  geoid_sep_m=gga.geoid_sep_m, quality=gga.quality, satellites=gga.satellites, hdop=gga.hdop,
                  t_mono=gga.t_mono, talker=gga.talker, sentence_types=("GGA",))


def _finite(x) -> bool:
    return x is not None and isinstance(x, (int, float)) and math.isfinite(x)


def _unusable(fix: GpsFix) -> str | None:
    """Why a fix claiming a position cannot enter the filter (None: it can)."""
    if fix.lat_deg is None or fix.lon_deg is None:
        return "half_position"
    if not (_finite(fix.lat_deg) and _finite(fix.lon_deg)) or abs(fix.lat_deg) > 90 or abs(fix.lon_deg) > 180:
        return "bad_position"
    if fix.quality is not None and not 0 <= fix.quality <= 8:
        return "bad_quality"
    for name in ("alt_msl_m", "hdop", "sigma_lat_m", "sigma_lon_m"):
        value = getattr(fix, name)
        if value is not None and not (_finite(value) and (name == "alt_msl_m" or value >= 0)):
            return f"bad_{name}"
    return None


def _bad_motion(fix: GpsFix) -> str | None:
    if fix.speed_mps is not None and not (_finite(fix.speed_mps) and fix.speed_mps >= 0):
        return "bad_speed_mps"
    if fix.course_deg is not None and not _finite(fix.course_deg):
        return "bad_course_deg"
    return None


@dataclass(frozen=True)
class GpsReading:
    """One receiver input in the filter's frame. ``epoch`` (the monitor's input) is stamped
    at arrival; the measurements at the time of validity."""

    fix: GpsFix
    t_arrival: float
    t_valid: float
    epoch: GpsEpoch
    east_m: float | None = None
    north_m: float | None = None
    sigma_m: float | None = None            # the receiver's stated sigma per axis (m)
    position: Measurement | None = None
    motion: Measurement | None = None       # GPS_VELOCITY while moving, SPEED when slow
    moving: bool = False
    refused: str | None = None              # why a fix that claimed a position gave none


class GpsAdapter:
    def __init__(self, plane: Plane | Datum, cfg):
        """``plane``: the loop's :class:`~edge.geodesy.Plane` (its datum chosen at the first fix
        with a position, like navsat_transform's), or a fixed datum; ``cfg``: the loop's
        :class:`~edge.loop.config.GpsConfig`."""
        self.plane = Plane.of(plane)
        self.cfg = cfg
        self.refused: Counter = Counter()    # fixes (or their motion) refused, by reason

    @property
    def datum(self) -> Datum:
        return self.plane.datum

    def reading(self, fix: GpsFix, t_arrival: float) -> GpsReading:
        g = self.cfg
        t = time_of_validity(fix, t_arrival, g.latency_s)
        claimed = fix.quality > 0 if fix.quality is not None else fix.rmc_status == "A"
        refused = _unusable(fix) if claimed else None
        gst = None
        if _finite(fix.sigma_lat_m) and _finite(fix.sigma_lon_m):
            gst = math.sqrt(0.5 * (fix.sigma_lat_m ** 2 + fix.sigma_lon_m ** 2))
        quality = fix.quality if fix.quality is not None else (1 if fix.has_fix else 0)
        if refused is not None:
            quality = 0                          # the monitor sees no fix
        epoch = GpsEpoch(t_arrival, quality, fix.satellites, fix.hdop if _finite(fix.hdop) else None, gst,
                         None if fix.rmc_status is None else fix.rmc_status == "A" and refused is None)
        if refused is not None:
            self.refused[refused] += 1
            return GpsReading(fix, t_arrival, t, epoch, refused=refused)
        if not fix.has_fix:
            return GpsReading(fix, t_arrival, t, epoch)
        self.plane.choose(fix.lat_deg, fix.lon_deg, fix.alt_msl_m)
        e, n = self.plane.to_local(fix.lat_deg, fix.lon_deg)
        e, n = float(e), float(n)
        sigma = gps_sigma_m(fix.sigma_lat_m, fix.sigma_lon_m, fix.hdop, uere_m=g.uere_m) or g.uere_m
        white = max(g.white_fraction * sigma, g.white_floor_m)
        position = Measurement("gps", Model.GPS_POSITION, (e, n), np.eye(2) * white ** 2, t, t_arrival)
        motion, moving = None, False
        bad_motion = _bad_motion(fix)
        if bad_motion is not None:
            self.refused[bad_motion] += 1
        elif fix.speed_mps is not None and fix.course_deg is not None and fix.speed_mps >= g.min_speed_mps:
            moving = True
            motion = Measurement("gps_velocity", Model.GPS_VELOCITY, (fix.speed_mps, math.radians(fix.course_deg)),
                                 np.diag([g.speed_sigma_mps ** 2, math.radians(g.course_sigma_deg) ** 2]), t,
                                 t_arrival)
        elif fix.speed_mps is not None:
            motion = Measurement("gps_speed", Model.SPEED, (fix.speed_mps,), [[g.speed_sigma_mps ** 2]], t,
                                 t_arrival)
        return GpsReading(fix, t_arrival, t, epoch, e, n, sigma, position, motion, moving)
