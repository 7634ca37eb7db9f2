"""A survey drive as the map builder needs it: the GPS fixes and compass headings on the session's
clock, smoothed over the whole drive into a trajectory (outliers refused), and the camera frames.

Smoothing (the geotags of the keyframes): east and north are each a Gaussian-kernel local-linear
regression on time (``window_s``), iteratively reweighted: fixes more than ``OUTLIER_SIGMAS``
robust sigmas (1.4826 MAD) from the curve get no weight, and the fit is repeated. Headings: the
compass (true: magnetic plus the declination) smoothed on the circle; the drive's apparent compass
bias, the median of (track course - compass) while moving straight, is reported, and applied only
where it is a miscalibration, not the course's own error: beyond ``COMPASS_TRUST_DEG`` and beyond 3
sigma of what the receiver's slow bias can turn the straight track's course by
(:func:`course_sigma_deg`). Otherwise not: at walking speed the smoothed course carries the
receiver's wandering bias. Without a compass, the track's course. Frames: ENU metres of the survey's datum (the first
session's first good fix, unless given); times seconds from each session's start.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from edge.adapters.gps import time_of_validity
from edge.angles import true_from_magnetic_deg, wrap_180
from edge.fusion.noise import gps_sigma_m
from edge.geodesy import Datum, geodetic_to_local
from edge.intrinsics import CameraIntrinsics, stated_intrinsics
from edge.lever_arm import LeverArm, session_lever_arm
from edge.loop.events import CompassEvent, FrameEvent, GpsEpochEvent
from edge.loop.playback import merged, session_start_ns
from edge.session import format as fmt
from edge.session.reader import SessionReader

OUTLIER_SIGMAS = 4.0
UERE_M = 5.8                    # a consumer receiver's range error (the loop's default)
RTK_SIGMA_M = {4: 0.03, 5: 0.5}  # GGA quality 4 (RTK fixed), 5 (RTK float): per axis; HDOP says nothing of them
GPS_LATENCY_S = 0.2
MOVING_MPS = 0.5
COMPASS_TRUST_DEG = 15.0        # a calibrated compass reads within a few degrees of true: a drive's apparent bias
                                # beyond this (and beyond what the track's course can be wrong by) is a miscalibration
SURVEY_BIAS_TAU_S = 60.0        # s: the survey receiver's slow bias, as the default receiver preset (bu353s4) models it


@dataclass
class Survey:
    path: str
    datum: Datum
    camera: CameraIntrinsics
    declination_deg: float
    gps_t: np.ndarray              # time of validity (s)
    gps_en: np.ndarray             # (k, 2) m
    gps_sigma_m: np.ndarray
    compass_t: np.ndarray
    compass_true_deg: np.ndarray
    frames: list[tuple[float, bytes]] = field(repr=False, default_factory=list)
    duration_s: float = 0.0
    arm: LeverArm = field(default_factory=LeverArm)   # where the camera sat from the GPS antenna
    camera_height_m: float | None = None             # above the ground, where the session states it


def session_intrinsics(reader: SessionReader, given: CameraIntrinsics | None) -> CameraIntrinsics:
    """The intrinsics given, else the session's camera calibration (``edge record --intrinsics``,
    the simulator), else an error naming the fix."""
    if given is not None:
        return given
    for m in reader.messages([fmt.TOPIC_CALIBRATION]):
        d = m.data
        if d is not None and len(d.K) == 9 and d.K[0] > 0:
            return CameraIntrinsics(int(d.width), int(d.height), d.K[0], d.K[4], d.K[2], d.K[5],
                                    tuple(d.D) if len(d.D) == 5 else (0.0,) * 5, {"source": "session calibration"})
    stated = stated_intrinsics(reader.metadata)
    if stated is not None:
        return stated
    raise ValueError(f"{reader.path}: no camera intrinsics in the session; calibrate the camera "
                     "(edge calibrate camera) and give --intrinsics FILE")


def read_survey(path, datum: Datum | None = None, intrinsics: CameraIntrinsics | None = None,
                declination_deg: float | None = None) -> Survey:
    reader = SessionReader(path)
    t0 = session_start_ns(reader)
    cam = session_intrinsics(reader, intrinsics)
    decl = declination_deg
    if decl is None:
        for m in reader.messages([fmt.TOPIC_COMPASS_CONFIG]):
            if m.data and m.data.get("declination_deg") is not None:
                decl = float(m.data["declination_deg"])
    gps, compass, frames = [], [], []
    for ev in merged(reader, t0):
        if isinstance(ev, GpsEpochEvent):
            f = ev.fix
            if f.has_fix and f.lat_deg is not None and f.lon_deg is not None and (f.quality or 1) not in (0, 6):
                sigma = RTK_SIGMA_M.get(f.quality) or gps_sigma_m(f.sigma_lat_m, f.sigma_lon_m, f.hdop,
                                                                   uere_m=UERE_M) or UERE_M
                gps.append((time_of_validity(f, ev.t, GPS_LATENCY_S), f.lat_deg, f.lon_deg, f.alt_msl_m, sigma))
        elif isinstance(ev, CompassEvent):
            compass.append((ev.t, ev.sample.magnetic_deg))
        elif isinstance(ev, FrameEvent):
            frames.append((ev.t, ev.frame))
    if len(gps) < 3:
        raise ValueError(f"{path}: {len(gps)} GPS fixes; a survey drive needs its GPS to geotag the keyframes")
    if not frames:
        raise ValueError(f"{path}: no camera frames")
    if datum is None:
        _, lat, lon, alt, _ = gps[0]
        datum = Datum(float(lat), float(lon), float(alt) if alt is not None else 0.0)
    g = np.array([(t, lat, lon, s) for t, lat, lon, _, s in gps], float)
    e, n = geodetic_to_local(g[:, 1], g[:, 2], datum)
    if compass and decl is None:
        raise ValueError(f"{path}: the session does not state the compass's declination; give --declination")
    c = np.array(compass, float).reshape(-1, 2)
    return Survey(str(path), datum, cam, float(decl or 0.0), g[:, 0], np.column_stack([e, n]), g[:, 3],
                  c[:, 0], np.asarray(true_from_magnetic_deg(c[:, 1], decl or 0.0), float) if len(c) else c[:, 1],
                  frames, float(max(frames[-1][0], g[-1, 0])), session_lever_arm(reader.metadata) or LeverArm(),
                  _stated_height(reader.metadata.get("camera_height_m")))


def _stated_height(value) -> float | None:
    """The session's camera height above the ground (m), where it states a plausible one."""
    try:
        h = float(value)
    except (TypeError, ValueError):
        return None
    return h if 0.05 <= h <= 10.0 else None


def _kernel_fit(t_query, t, y, w, window_s):
    """Local-linear Gaussian-kernel regression of y(t) (weights w) at t_query."""
    out = np.empty(len(t_query))
    for i, tq in enumerate(t_query):
        k = w * np.exp(-0.5 * ((t - tq) / window_s) ** 2)
        sw = k.sum()
        if sw < 1e-9:
            out[i] = np.nan
            continue
        tm = (k * t).sum() / sw
        ym = (k * y).sum() / sw
        var = (k * (t - tm) ** 2).sum()
        slope = (k * (t - tm) * (y - ym)).sum() / var if var > 1e-9 else 0.0
        out[i] = ym + slope * (tq - tm)
    return out


@dataclass
class Trajectory:
    """The smoothed drive: position and true heading as functions of time."""

    t: np.ndarray
    en: np.ndarray
    heading_deg: np.ndarray
    speed_mps: np.ndarray
    inlier: np.ndarray             # per GPS fix: used (True) or refused as an outlier
    residual_m: np.ndarray         # per GPS fix: its distance from the smoothed track
    compass_bias_deg: float | None
    compass_bias_applied: bool = False     # the headings are the compass plus its bias (a miscalibrated compass)
    course_sigma_deg: float | None = None  # one sigma of the straight track's course (the bias's yardstick)

    def at(self, tq):
        e = np.interp(tq, self.t, self.en[:, 0])
        n = np.interp(tq, self.t, self.en[:, 1])
        h = np.degrees(np.interp(tq, self.t, np.unwrap(np.radians(self.heading_deg)))) % 360.0
        return e, n, h


def course_sigma_deg(straight_s: float, straight_m: float, bias_sigma_m: float, bias_tau_s: float) -> float:
    """One sigma (deg) of a track's course over ``straight_m`` metres driven straight in
    ``straight_s`` seconds, from the receiver's slow bias (first-order Gauss-Markov, ``bias_sigma_m``
    per axis, time constant ``bias_tau_s``): the bias's change across the stretch, sigma * sqrt(2
    (1 - exp(-T/tau))), across its length. 90 where nothing was driven."""
    if not straight_m > 0:
        return 90.0
    change = bias_sigma_m * math.sqrt(2.0 * (1.0 - math.exp(-max(straight_s, 0.0) / bias_tau_s)))
    return math.degrees(math.atan2(change, straight_m))


def smooth(s: Survey, window_s: float = 2.0, step_s: float = 0.1) -> Trajectory:
    w = 1.0 / np.maximum(s.gps_sigma_m, 0.01) ** 2
    keep = np.ones(len(s.gps_t), bool)
    for _ in range(4):
        fit_e = _kernel_fit(s.gps_t, s.gps_t, s.gps_en[:, 0], w * keep, window_s)
        fit_n = _kernel_fit(s.gps_t, s.gps_t, s.gps_en[:, 1], w * keep, window_s)
        r = np.hypot(s.gps_en[:, 0] - fit_e, s.gps_en[:, 1] - fit_n)
        scale = max(1.4826 * float(np.median(r[keep])), 0.05)
        new = r <= OUTLIER_SIGMAS * scale
        if np.array_equal(new, keep):
            break
        keep = new
    t = np.arange(max(s.gps_t[0], 0.0), s.gps_t[-1] + 1e-9, step_s)
    en = np.column_stack([_kernel_fit(t, s.gps_t, s.gps_en[:, 0], w * keep, window_s),
                          _kernel_fit(t, s.gps_t, s.gps_en[:, 1], w * keep, window_s)])
    v = np.gradient(en, step_s, axis=0)
    speed = np.hypot(v[:, 0], v[:, 1])
    course = np.degrees(np.arctan2(v[:, 0], v[:, 1])) % 360.0
    bias, applied, sigma = None, False, None
    if len(s.compass_t) > 10:
        ang = np.radians(s.compass_true_deg)
        cs = _kernel_fit(t, s.compass_t, np.cos(ang), np.ones(len(ang)), 0.3)
        sn = _kernel_fit(t, s.compass_t, np.sin(ang), np.ones(len(ang)), 0.3)
        compass = np.degrees(np.arctan2(sn, cs)) % 360.0
        turn = np.abs(np.gradient(np.unwrap(np.radians(course)), step_s))
        straight = (speed > MOVING_MPS) & (turn < math.radians(5.0))
        if straight.sum() > 20:
            bias = float(np.median(wrap_180(course[straight] - compass[straight])))
            sigma = course_sigma_deg(straight.sum() * step_s, float(speed[straight].sum() * step_s),
                                     float(np.median(s.gps_sigma_m)), SURVEY_BIAS_TAU_S)
            applied = abs(bias) > max(COMPASS_TRUST_DEG, 3.0 * sigma)
        # a bias within the course's own error is reported, not applied: at walking speed the smoothed
        # GPS course carries the receiver's wandering bias (degrees per 100 m)
        heading = (compass + bias) % 360.0 if applied else compass
    else:
        heading = course
    return Trajectory(t, en, heading, speed, keep, r, bias, applied, sigma)
