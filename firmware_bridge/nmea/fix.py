"""One GPS epoch: the fix a receiver reports, or the fix we emit as a receiver."""

from __future__ import annotations

import datetime as dt
import math
from dataclasses import dataclass


@dataclass(frozen=True, kw_only=True)
class GpsFix:
    """A receiver's solution for one epoch.

    Frames and units: WGS84 latitude and longitude in degrees (north and east positive);
    altitude above mean sea level and geoid separation in metres; speed over ground in
    m/s; course over ground and ``heading_deg`` in degrees clockwise from true north;
    ``mag_var_deg`` magnetic variation, east positive; GST sigmas in metres (one sigma);
    ``t_mono`` the host's monotonic clock when the epoch's first sentence arrived,
    ``t_mono_last`` when its last one did (seconds).

    ``quality`` is the GGA fix quality (0 invalid, 1 GPS, 2 DGPS, 4 RTK fixed,
    5 RTK float, 6 dead reckoning, ...), None when the epoch had no GGA.
    """

    utc: dt.datetime | None = None
    time_of_day: dt.time | None = None
    lat_deg: float | None = None
    lon_deg: float | None = None
    alt_msl_m: float | None = None
    geoid_sep_m: float | None = None
    quality: int | None = None
    satellites: int | None = None
    satellites_in_view: int | None = None
    hdop: float | None = None
    pdop: float | None = None
    vdop: float | None = None
    fix_type: int | None = None
    rms_m: float | None = None
    semi_major_m: float | None = None
    semi_minor_m: float | None = None
    orientation_deg: float | None = None
    sigma_lat_m: float | None = None
    sigma_lon_m: float | None = None
    sigma_alt_m: float | None = None
    rmc_status: str | None = None
    mode: str | None = None
    speed_mps: float | None = None
    course_deg: float | None = None
    heading_deg: float | None = None
    mag_var_deg: float | None = None
    talker: str | None = None
    sentence_types: tuple[str, ...] = ()
    t_mono: float | None = None
    t_mono_last: float | None = None

    @property
    def has_position(self) -> bool:
        """Both coordinates present, finite and on the globe (never half a position)."""
        lat, lon = self.lat_deg, self.lon_deg
        return (lat is not None and lon is not None and math.isfinite(lat) and math.isfinite(lon)
                and abs(lat) <= 90.0 and abs(lon) <= 180.0)

    @property
    def has_fix(self) -> bool:
        """True when the receiver claims a position and there is one (``has_position``):
        GGA quality above 0, or, without a GGA, RMC status 'A'."""
        if self.quality is not None:
            return self.quality > 0 and self.has_position
        return self.rmc_status == "A" and self.has_position

    def to_json(self) -> dict:
        """A JSON-ready dict; times in ISO 8601, None for absent fields."""
        out = {}
        for name in self.__dataclass_fields__:
            value = getattr(self, name)
            if isinstance(value, (dt.datetime, dt.time)):
                value = value.isoformat()
            elif isinstance(value, tuple):
                value = list(value)
            out[name] = value
        out["has_fix"] = self.has_fix
        return out
