"""What the loop publishes: NMEA like a GPS receiver (through ``firmware_bridge``'s emitter and
sinks) and an output session (MCAP) that shows in Foxglove why the filter did what it did.

NMEA of a fused fix: position from the published track (:class:`PublishedTrack`: the filter's
position, followed at the filter's speed, so that position increments agree with the speed sent);
altitude and geoid separation from :class:`AltitudeFilter` (one altitude, in GGA and in the output
MCAP); HDOP and GST (error ellipse, sigmas) from the filter's covariance; HDT from its heading (none
while its sigma passes ``HDT_MAX_SIGMA_DEG``: a stale or frozen compass sends no yaw);
speed and course from its state. GGA quality is the receiver's while GPS feeds the fix,
``vision_quality`` while it does not (1 for ArduPilot, which treats 6 as no fix; 6 for consumers
that understand dead reckoning), and 0 (no fix: empty position, 00 satellites) before the filter is
initialised or once its sigma passes ``max_sigma_m``.
"""

from __future__ import annotations

import datetime as dt
import math
from dataclasses import dataclass

from firmware_bridge.nmea.fix import GpsFix
from firmware_bridge.nmea_out.sinks import FileSink, PtySink, SerialSink, Sink, TcpSink

from ..fusion.noise import error_ellipse, hdop_for
from ..geodesy import Datum, Plane, local_to_geodetic
from ..session import format as fmt
from ..session.writer import SessionWriter
from .config import OutputConfig
from .loop import FusedState, HealthEvent
from .sinkspec import parse_sink_spec


HDT_MAX_SIGMA_DEG = 10.0     # a heading less certain than this is not sent (no HDT): an autopilot that
                             # takes its yaw from HDT must not take a stale compass's guess


def make_sink(spec: str) -> Sink:
    """A sink from its configuration string: pty:PATH, serial:DEVICE@BAUD, tcp:PORT, file:PATH
    (:func:`~edge.loop.sinkspec.parse_sink_spec`; its error is a ValueError)."""
    s = parse_sink_spec(spec)
    if s.kind == "pty":
        return PtySink(s.path)
    if s.kind == "serial":
        return SerialSink(s.path, s.baud)
    if s.kind == "tcp":
        return TcpSink(s.port)
    return FileSink(s.path)


@dataclass(frozen=True)
class TrackPoint:
    """A published position (ENU of the loop's plane, m) and how it relates to the filter's:
    ``gap_m`` the distance between them, ``reset`` whether this epoch moved onto the filter at once."""

    east_m: float
    north_m: float
    gap_m: float = 0.0
    reset: bool = False


class PublishedTrack:
    """The position the outputs publish: the filter's, followed at the filter's own speed.

    A filter's position jumps when a measurement corrects it (metres at a GPS epoch) while its
    speed stays small; a consumer that differentiates positions (gpsd, an autopilot's EKF) then sees
    impossible speeds. Each epoch the published point moves by the filter's velocity (its speed,
    at least 0, along its heading) times dt, plus a correction toward the filter's position of at
    most ``slew_mps`` x dt: its increments agree with the speed sent to within ``slew_mps``. Where
    it lies more than ``reset_m`` from the filter (or ``reset_sigmas`` of the filter's sigma,
    whichever is larger) -- the filter was reset, or jumped further than slewing would make up for
    in a few seconds -- it moves onto the filter at once: a reset, counted (``resets``) and flagged
    in the status, never an impossible speed in RMC/VTG. A gap of more than ``max_dt_s`` between
    epochs, a filter not yet placed, or a filter whose ``resets`` counter moved (where
    :class:`FusedState` has one) also start the track over at the filter.
    """

    def __init__(self, slew_mps: float = 0.5, reset_m: float = 3.0, reset_sigmas: float = 1.0,
                 max_dt_s: float = 1.5):
        self.slew_mps, self.reset_m, self.reset_sigmas, self.max_dt_s = slew_mps, reset_m, reset_sigmas, max_dt_s
        self.resets = 0
        self._last: tuple[float, float, float] | None = None      # t, east, north
        self._filter_resets = None

    def follow(self, state: FusedState) -> TrackPoint | None:
        """The published position for ``state``; None while the filter has no fix."""
        if not state.initialised:
            self._last = None
            return None
        fe, fn = state.east_m, state.north_m
        counter = state.resets
        filter_reset = counter is not None and self._filter_resets is not None and counter != self._filter_resets
        self._filter_resets = counter
        last = self._last
        if last is None or not 0.0 < state.t - last[0] <= self.max_dt_s:
            self._last = (state.t, fe, fn)
            return TrackPoint(fe, fn)
        dt_s = state.t - last[0]
        v = max(state.speed_mps, 0.0) if math.isfinite(state.speed_mps) else 0.0
        h = math.radians(state.heading_deg) if math.isfinite(state.heading_deg) else 0.0
        pe, pn = last[1] + v * math.sin(h) * dt_s, last[2] + v * math.cos(h) * dt_s
        de, dn = fe - pe, fn - pn
        gap = math.hypot(de, dn)
        limit = max(self.reset_m, self.reset_sigmas * state.sigma_m)
        if filter_reset or gap > limit:
            self.resets += 1
            self._last = (state.t, fe, fn)
            return TrackPoint(fe, fn, gap, True)
        step = self.slew_mps * dt_s
        if gap > step:
            pe, pn = pe + de * step / gap, pn + dn * step / gap
        else:
            pe, pn = fe, fn
        self._last = (state.t, pe, pn)
        return TrackPoint(pe, pn, math.hypot(fe - pe, fn - pn))


class AltitudeFilter:
    """One altitude for all the outputs (GGA and the output MCAP's fused fix): metres above mean
    sea level, the GPS altitude smoothed exponentially (time constant ``tau_s``; a receiver's
    altitude wanders metres between epochs), each epoch's step toward it at most ``clip_m`` (a
    jump near a facade moves it slowly); the map datum's altitude until the first GPS altitude.

    Geoid separation (GGA field 11; ROS adds it to the altitude and gets NaN where it is empty):
    the receiver's newest, else ``default_geoid_sep_m`` (a test stream's), else empty: no geoid model ships with edge, and a made-up separation would be a silent error
    of tens of metres in the ellipsoidal height.
    """

    def __init__(self, datum_alt_m: float, tau_s: float = 10.0, clip_m: float = 2.0,
                 default_geoid_sep_m: float | None = None):
        self.alt_m = float(datum_alt_m)
        self.tau_s, self.clip_m = tau_s, clip_m
        self.geoid_sep_m = default_geoid_sep_m
        self.from_gps = False
        self._t: float | None = None

    def gps(self, t: float, alt_msl_m: float | None, geoid_sep_m: float | None) -> None:
        """A receiver epoch at loop time ``t`` (s)."""
        if geoid_sep_m is not None and math.isfinite(geoid_sep_m):
            self.geoid_sep_m = float(geoid_sep_m)
        if alt_msl_m is None or not math.isfinite(alt_msl_m):
            return
        if not self.from_gps or self._t is None:
            self.alt_m, self.from_gps = float(alt_msl_m), True
        else:
            weight = 1.0 - math.exp(-max(t - self._t, 0.0) / self.tau_s)
            step = weight * (alt_msl_m - self.alt_m)
            self.alt_m += max(-self.clip_m, min(self.clip_m, step))
        self._t = t


def nmea_fix(state: FusedState, datum: Datum, utc: dt.datetime, cfg: OutputConfig, uere_m: float,
             last_gps: GpsFix | None, position: TrackPoint | None = None,
             altitude: AltitudeFilter | None = None) -> GpsFix:
    """The GPS epoch that stands for a fused state: at ``position`` (default: the filter's), at
    ``altitude``'s height and geoid separation (default: the newest GPS fix's, else the datum's)."""
    valid = state.initialised and state.sigma_m <= cfg.max_sigma_m
    if not valid:
        return GpsFix(utc=utc, quality=0, satellites=0, hdop=99.99, rmc_status="V")
    east, north = (state.east_m, state.north_m) if position is None else (position.east_m, position.north_m)
    lat, lon = local_to_geodetic(east, north, datum)
    gps_feeds = state.mode in ("gps", "gps+vision") and last_gps is not None
    if gps_feeds:
        quality = last_gps.quality or 1
        sats = last_gps.satellites if last_gps.satellites is not None else cfg.vision_satellites
    else:
        quality, sats = cfg.vision_quality, cfg.vision_satellites
    if altitude is not None:
        alt, geoid = altitude.alt_m, altitude.geoid_sep_m
    else:
        alt = last_gps.alt_msl_m if last_gps is not None and last_gps.alt_msl_m is not None else datum.alt_m
        geoid = last_gps.geoid_sep_m if last_gps is not None else None
    major, minor, orient = error_ellipse(state.cov_en)
    hdop = max(hdop_for(state.cov_en, uere_m), 0.5)
    moving = state.speed_mps >= 0.3
    return GpsFix(utc=utc, lat_deg=float(lat), lon_deg=float(lon), alt_msl_m=round(float(alt), 2), geoid_sep_m=geoid,
                  quality=int(quality), satellites=int(sats), hdop=round(hdop, 2), pdop=round(1.6 * hdop, 2),
                  vdop=round(1.3 * hdop, 2), fix_type=3, rms_m=round(math.hypot(major, minor), 2),
                  semi_major_m=round(major, 2), semi_minor_m=round(minor, 2), orientation_deg=round(orient, 1),
                  sigma_lat_m=round(math.sqrt(max(state.cov_en[1, 1], 0.0)), 2),
                  sigma_lon_m=round(math.sqrt(max(state.cov_en[0, 0], 0.0)), 2),
                  sigma_alt_m=round(2.0 * state.sigma_m, 2), rmc_status="A",
                  speed_mps=round(max(state.speed_mps, 0.0), 3),
                  course_deg=round(state.heading_deg % 360.0, 2) if moving else None,
                  heading_deg=round(state.heading_deg % 360.0, 2)
                  if state.heading_sigma_deg <= HDT_MAX_SIGMA_DEG else None,
                  mag_var_deg=last_gps.mag_var_deg if last_gps is not None else None)


class OutputSession:
    """The output MCAP: fused fix, the GPS as read, each vision estimate, detections as image
    annotations over the processed frames (copied to ``/camera/image`` so the file stands alone),
    health transitions and the loop's status."""

    def __init__(self, path, metadata: dict, plane: Plane | Datum):
        self.writer = SessionWriter(path, metadata)
        self.plane = Plane.of(plane)

    @property
    def datum(self) -> Datum:
        return self.plane.datum

    def _ll(self, e, n):
        lat, lon = local_to_geodetic(e, n, self.datum)
        return float(lat), float(lon)

    def fused(self, t_ns: int, state: FusedState, extra: dict | None = None, position: TrackPoint | None = None,
              alt_m: float | None = None) -> None:
        """The fused fix as published (``position``, default the filter's; ``alt_m`` m above mean
        sea level, the GGA's; default the datum's) and the loop's status."""
        if state.initialised:
            e, n = (state.east_m, state.north_m) if position is None else (position.east_m, position.north_m)
            lat, lon = self._ll(e, n)
            self.writer.location(t_ns, lat, lon, self.datum.alt_m if alt_m is None else alt_m, state.heading_deg,
                                 topic=fmt.TOPIC_FUSED_FIX, cov_en=state.cov_en)
        self.writer.write(fmt.TOPIC_STATUS, t_ns, {
            "gps": state.gps_state, "compass": state.compass_state, "camera": state.camera_state, "mode": state.mode,
            "sigma_m": round(state.sigma_m, 3), "heading_sigma_deg": round(state.heading_sigma_deg, 3),
            "speed_mps": round(state.speed_mps, 3), **(extra or {})})

    def gps(self, t_ns: int, fix: GpsFix, sigma_m: float | None) -> None:
        if fix.has_fix:
            self.writer.location(t_ns, fix.lat_deg, fix.lon_deg, fix.alt_msl_m or 0.0, fix.course_deg,
                                 sigma_m=sigma_m, topic=fmt.TOPIC_GPS_INPUT)

    def vision(self, t_ns: int, estimates: dict) -> None:
        for method, est in estimates.items():
            self.writer.location(t_ns, est.latitude, est.longitude, self.datum.alt_m, est.heading_deg,
                                 sigma_m=est.sigma_m, topic=fmt.TOPIC_VISION_PREFIX + method)

    def frame(self, t_ns: int, jpeg: bytes, detections, score_threshold: float) -> None:
        self.writer.image(t_ns, jpeg)
        msg = fmt.ImageAnnotations()
        keep = detections.scores >= score_threshold
        for box, label, score in zip(detections.boxes[keep], detections.labels[keep], detections.scores[keep]):
            x0, y0, x1, y1 = (float(v) for v in box)
            p = msg.points.add()
            p.timestamp.FromNanoseconds(int(t_ns))
            p.type = p.Type.LINE_LOOP
            for x, y in ((x0, y0), (x1, y0), (x1, y1), (x0, y1)):
                q = p.points.add()
                q.x, q.y = x, y
            p.outline_color.r, p.outline_color.g, p.outline_color.a = 1.0, 0.8, 1.0
            p.thickness = 2.0
            text = msg.texts.add()
            text.timestamp.FromNanoseconds(int(t_ns))
            text.position.x, text.position.y = x0, max(y0 - 2.0, 8.0)
            text.text = f"{detections.classes[int(label) - 1]} {float(score):.2f}"
            text.font_size = 10.0
            text.text_color.r = text.text_color.g = text.text_color.b = text.text_color.a = 1.0
            text.background_color.a = 0.6
        self.writer.write(fmt.TOPIC_DETECTIONS, t_ns, msg)

    def health(self, t_ns: int, event: HealthEvent) -> None:
        self.writer.write(fmt.TOPIC_HEALTH, t_ns, {"sensor": event.sensor, "old": event.old, "new": event.new,
                                                   "reason": event.reason})

    def nmea(self, t_ns: int, data: bytes) -> None:
        if data:
            self.writer.nmea(t_ns, data, topic=fmt.TOPIC_NMEA_OUT)

    def close(self) -> None:
        self.writer.close()

