"""``edge import gopro``: a GoPro clip with GPMF telemetry becomes a session.

* Video frames (OpenCV) become ``/camera/image`` JPEGs, centre-cropped to 4:3 and scaled
  to 320 x 240 like the robot's camera (``--keep-size`` keeps the original).
* GPS5 samples become a receiver's serial stream on ``/gps/nmea`` (GGA, RMC, VTG, GSA
  from the project's NMEA encoder, one epoch per sample, HDOP from GPSP, course from
  successive positions) and ``/gps/fix`` for Foxglove's map.
* MAGN samples become HMC5883L counts (1090 LSB/gauss) on ``/compass/raw``, so that the
  compass path (emulator, driver, heading) replays them. The GoPro MAX writes four
  values per sample and its readings are tenths of a microtesla despite its "uT" unit
  label (their magnitude is then the earth's ~50 uT); the first three are the axes.

Times: the first GPSU (UTC) of the clip is the start; video and telemetry follow their
MP4 sample times.
"""

from __future__ import annotations

import datetime as dt
import os
from pathlib import Path

import cv2
import numpy as np

from firmware_bridge.nmea.encode import encode_epoch
from firmware_bridge.nmea.fix import GpsFix

from edge.frames import to_320x240
from edge.geodesy import bearing_deg, haversine_m
from edge.session.writer import SessionWriter
from .gpmf import gps_samples, magnetometer
from .mp4 import tracks

EPOCH = dt.datetime(1970, 1, 1, tzinfo=dt.timezone.utc)
HMC_LSB_PER_GAUSS = 1090.0


def import_gopro(mp4: str | os.PathLike, out: str | os.PathLike, keep_size: bool = False, jpeg_quality: int = 90,
                 progress=print, with_gps: bool = True) -> dict:
    """``with_gps=False`` leaves the GPS out (a camera-and-compass session, to try vision alone)."""
    data = Path(mp4).read_bytes()
    all_tracks = tracks(data)
    meta_track = next((t for t in all_tracks if t.codec == b"gpmd"), None)
    if meta_track is None:
        raise ValueError(f"{mp4}: no GPMF ('gpmd') telemetry track")
    gps, mag = [], []  # (t_s from clip start, ...)
    for offset, size, start, duration in zip(meta_track.sample_offsets, meta_track.sample_sizes,
                                             meta_track.sample_times, meta_track.sample_durations, strict=True):
        payload = data[offset:offset + size]
        samples = gps_samples(payload, duration)
        for k, s in enumerate(samples):
            gps.append((start + duration * k / max(len(samples), 1), s))
        values, _ = magnetometer(payload)
        for k, v in enumerate(values):
            mag.append((start + duration * k / max(len(values), 1), v[:3]))
    utc0 = next((s.utc for _, s in gps if s.utc is not None), None)
    if utc0 is None:
        utc0 = dt.datetime.fromtimestamp(os.path.getmtime(mp4), dt.timezone.utc)
    else:
        utc0 = utc0 - dt.timedelta(seconds=gps[0][0])
    t0_ns = int((utc0 - EPOCH).total_seconds() * 1e9)

    def ns(t: float) -> int:
        return t0_ns + int(round(t * 1e9))

    mag_ut = np.array([m for _, m in mag]) if mag else np.zeros((0, 3))
    tenths = bool(len(mag_ut) and np.median(np.linalg.norm(mag_ut, axis=1)) > 200)
    if tenths:
        mag_ut = mag_ut / 10.0
    video = next((t for t in all_tracks if t.handler == b"vide"), None)
    metadata = {"generator": "edge import gopro", "source": os.fspath(mp4), "start_utc": utc0.isoformat(),
                "camera": {"width": 320, "height": 240, "note": "GoPro, centre-cropped to 4:3; intrinsics unknown"}
                if not keep_size else {"note": "GoPro, original size; intrinsics unknown"},
                "compass": {"chip": "hmc5883l", "lsb_per_gauss": HMC_LSB_PER_GAUSS,
                            "source": "GoPro MAGN converted to HMC5883L counts",
                            "magn_units": "0.1 uT (rescaled)" if tenths else "uT"},
                "gps": {"receiver": "GoPro GPS5 converted to NMEA"}}
    events: list[tuple[float, int, str, object]] = []
    prev = None
    if not with_gps:
        metadata["gps"] = {"receiver": "none (left out at import)"}
    for t, s in gps if with_gps else []:
        course = None
        if prev is not None and haversine_m(prev.lat_deg, prev.lon_deg, s.lat_deg, s.lon_deg) > 0.05:
            course = bearing_deg(prev.lat_deg, prev.lon_deg, s.lat_deg, s.lon_deg)
        prev = s
        fix = GpsFix(utc=s.utc or (utc0 + dt.timedelta(seconds=t)), lat_deg=float(s.lat_deg), lon_deg=float(s.lon_deg),
                     alt_msl_m=float(s.alt_m), quality=1 if s.fix >= 2 else 0, hdop=round(s.dop, 2),
                     fix_type=int(s.fix) if s.fix else 1, speed_mps=float(s.speed_2d_mps), course_deg=course)
        events.append((t, 2, "nmea", b"".join(encode_epoch(fix, ("GGA", "RMC", "VTG", "GSA"), "GP"))))
        events.append((t, 1, "fix", fix))
    rate = 1.0 / np.median(np.diff([t for t, _ in mag])) if len(mag) > 1 else 0.0
    for (t, _), v in zip(mag, mag_ut, strict=True):
        events.append((t, 1, "mag", np.rint(v / 100.0 * HMC_LSB_PER_GAUSS).astype(int)))
    events.sort(key=lambda e: (e[0], e[1]))
    writer = SessionWriter(out, metadata)
    writer.write("/compass/config", ns(0.0), {"chip": "hmc5883l", "address": 0x1E, "lsb_per_gauss": HMC_LSB_PER_GAUSS,
                                             "rate_hz": round(float(rate), 3), "source": "GoPro MAGN"})
    cap = cv2.VideoCapture(os.fspath(mp4))
    frames = 0
    e_i = 0
    times = video.sample_times if video else []
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        t = times[frames] if frames < len(times) else frames / 30.0
        while e_i < len(events) and events[e_i][0] <= t:
            _write(writer, ns, events[e_i])
            e_i += 1
        img = frame if keep_size else to_320x240(frame)
        ok, jpeg = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality])
        writer.image(ns(t), jpeg.tobytes())
        frames += 1
        if progress and frames % 100 == 0:
            progress(f"  {frames} frames")
    cap.release()
    for event in events[e_i:]:
        _write(writer, ns, event)
    writer.close()
    fixes = [e[3] for e in events if e[2] == "fix"]
    return {"file": os.fspath(out), "frames": frames, "video_s": round(sum(video.sample_durations), 3) if video else 0,
            "gps_fixes": len(fixes), "magnetometer_samples": len(mag), "magnetometer_hz": round(float(rate), 2),
            "first_fix": [fixes[0].lat_deg, fixes[0].lon_deg] if fixes else None, "start_utc": utc0.isoformat()}


def _write(writer: SessionWriter, ns, event) -> None:
    t, _, kind, payload = event
    if kind == "nmea":
        writer.nmea(ns(t), payload)
    elif kind == "mag":
        writer.compass(ns(t), payload, overflow=bool(np.any(np.abs(payload) > 2047)))
    elif kind == "fix":
        sigma = None if payload.hdop is None else payload.hdop * 2.5
        writer.location(ns(t), payload.lat_deg, payload.lon_deg, payload.alt_msl_m,
                        None if payload.course_deg is None else payload.course_deg, sigma, topic="/gps/fix",
                        frame_id="gps")
