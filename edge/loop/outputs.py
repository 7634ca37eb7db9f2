"""What the loop publishes: NMEA like a GPS receiver (through ``firmware_bridge``'s emitter and
sinks) and an output session (MCAP) that shows in Foxglove why the filter did what it did.

NMEA of a fused fix: position from the filter; HDOP and GST (error ellipse, sigmas) from its
covariance; HDT from its heading; speed and course from its state. GGA quality is the
receiver's while GPS feeds the fix, ``vision_quality`` while it does not (1 for ArduPilot,
which treats 6 as no fix; 6 for consumers that understand dead reckoning), and 0 (no fix)
before the filter is initialised or once its sigma passes ``max_sigma_m``.
"""

from __future__ import annotations

import datetime as dt
import math

from firmware_bridge.nmea.fix import GpsFix
from firmware_bridge.nmea_out.sinks import FileSink, PtySink, SerialSink, Sink, TcpSink

from ..fusion.noise import error_ellipse, hdop_for
from ..geodesy import Datum, Plane, local_to_geodetic
from ..session import format as fmt
from ..session.writer import SessionWriter
from .config import OutputConfig
from .loop import FusedState, HealthEvent


def make_sink(spec: str) -> Sink:
    """A sink from its configuration string: pty:PATH, serial:DEVICE@BAUD, tcp:PORT, file:PATH."""
    kind, _, rest = spec.partition(":")
    if kind == "pty":
        return PtySink(rest)
    if kind == "serial":
        device, _, baud = rest.partition("@")
        return SerialSink(device, int(baud or 9600))
    if kind == "tcp":
        return TcpSink(int(rest))
    if kind == "file":
        return FileSink(rest)
    raise ValueError(f"unknown NMEA output {spec!r}")


def nmea_fix(state: FusedState, datum: Datum, utc: dt.datetime, cfg: OutputConfig, uere_m: float,
             last_gps: GpsFix | None) -> GpsFix:
    """The GPS epoch that stands for a fused state."""
    valid = state.initialised and state.sigma_m <= cfg.max_sigma_m
    if not valid:
        return GpsFix(utc=utc, quality=0, satellites=0, hdop=99.99, rmc_status="V")
    lat, lon = local_to_geodetic(state.east_m, state.north_m, datum)
    gps_feeds = state.mode in ("gps", "gps+vision") and last_gps is not None
    if gps_feeds:
        quality = last_gps.quality or 1
        sats = last_gps.satellites if last_gps.satellites is not None else cfg.vision_satellites
    else:
        quality, sats = cfg.vision_quality, cfg.vision_satellites
    alt = last_gps.alt_msl_m if last_gps is not None and last_gps.alt_msl_m is not None else datum.alt_m
    geoid = last_gps.geoid_sep_m if last_gps is not None else None
    major, minor, orient = error_ellipse(state.cov_en)
    hdop = max(hdop_for(state.cov_en, uere_m), 0.5)
    moving = state.speed_mps >= 0.3
    return GpsFix(utc=utc, lat_deg=float(lat), lon_deg=float(lon), alt_msl_m=float(alt), geoid_sep_m=geoid,
                  quality=int(quality), satellites=int(sats), hdop=round(hdop, 2), pdop=round(1.6 * hdop, 2),
                  vdop=round(1.3 * hdop, 2), fix_type=3, rms_m=round(math.hypot(major, minor), 2),
                  semi_major_m=round(major, 2), semi_minor_m=round(minor, 2), orientation_deg=round(orient, 1),
                  sigma_lat_m=round(math.sqrt(max(state.cov_en[1, 1], 0.0)), 2),
                  sigma_lon_m=round(math.sqrt(max(state.cov_en[0, 0], 0.0)), 2),
                  sigma_alt_m=round(2.0 * state.sigma_m, 2), rmc_status="A",
                  speed_mps=round(max(state.speed_mps, 0.0), 3),
                  course_deg=round(state.heading_deg % 360.0, 2) if moving else None,
                  heading_deg=round(state.heading_deg % 360.0, 2),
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

    def fused(self, t_ns: int, state: FusedState, extra: dict | None = None) -> None:
        if state.initialised:
            lat, lon = self._ll(state.east_m, state.north_m)
            self.writer.location(t_ns, lat, lon, self.datum.alt_m, state.heading_deg, topic=fmt.TOPIC_FUSED_FIX,
                                 cov_en=state.cov_en)
        self.writer.write(fmt.TOPIC_STATUS, t_ns, {
            "gps": state.gps_state, "compass": state.compass_state, "mode": state.mode,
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

