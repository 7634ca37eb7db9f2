"""A consumer GPS receiver like the paper's GlobalSat BU-353-S4, with named degradations.

Open sky: a horizontal error made of a slowly wandering bias (first-order Gauss-Markov,
``tau_s``) plus white noise, tuned so that the mean horizontal error is about 4.9 m
(the paper's figure); vertical error about twice as large. HDOP near 1, 8-11 satellites.

Degradations, each a labelled span:
  ``multipath``  near tall facades: a jump of 10-60 m, held (with jitter) for 5-60 s;
  ``drift``      a slowly growing offset (0.1-0.5 m/s) that recovers;
  ``outage``     no fix at all (GGA quality 0, RMC status V).
Whether a span shows in the receiver's own indicators is drawn per span: ``revealed``
spans drop satellites and raise HDOP, hidden ones (the hard case) do not.
Errors are in ENU metres; outputs are ``GpsFix`` records the project's NMEA emulator
writes as the receiver would.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import math
from dataclasses import dataclass, field

import numpy as np

from edge.geodesy import Datum, local_to_geodetic
from firmware_bridge.nmea.fix import GpsFix

from .profiles import OUTAGE_GAP_S, RTK, GpsProfile

OPEN_SKY_BIAS_M = GpsProfile.bias_sigma_m    # per axis, one sigma (the default profile's)
OPEN_SKY_NOISE_M = GpsProfile.white_sigma_m  # per axis, one sigma
"""Together about 3.9 m per axis: a mean horizontal error of 3.9 * sqrt(pi / 2) = 4.9 m."""
GRADES = {"consumer": GpsProfile(), "rtk": RTK}   # the receivers of ``--gps-grade``


@dataclass
class Degradation:
    kind: str  # multipath, drift, outage
    start_s: float
    end_s: float
    revealed: bool
    offset_en: tuple[float, float] = (0.0, 0.0)  # multipath: the jump; drift: rate (m/s)

    def active(self, t: float) -> bool:
        return self.start_s <= t < self.end_s

    def to_json(self) -> dict:
        return {"sensor": "gps", **self.__dict__}


def open_sky_error(rng: np.random.Generator) -> np.ndarray:
    """One draw of the stationary open-sky horizontal error (east, north), metres."""
    return rng.normal(0.0, OPEN_SKY_BIAS_M, 2) + rng.normal(0.0, OPEN_SKY_NOISE_M, 2)


@dataclass
class GpsSimulator:
    """Produces one fix per call to ``fix_at`` for increasing times ``t`` (s), as the receiver of
    ``profile`` would (or of ``grade``: ``consumer``, the default profile, or ``rtk``)."""

    datum: Datum
    start_utc: dt.datetime
    rng: np.random.Generator
    degradations: list[Degradation] = field(default_factory=list)
    grade: str = "consumer"         # or "rtk" (GRADES); a ``profile`` given wins
    profile: GpsProfile | None = None
    _bias: np.ndarray = field(default_factory=lambda: np.zeros(3))
    _t: float | None = None

    def __post_init__(self):
        if self.profile is None:
            if self.grade not in GRADES:
                raise ValueError(f"unknown GPS grade {self.grade!r}; choose from {', '.join(GRADES)}")
            self.profile = GRADES[self.grade]
        p = self.profile
        self.tau_s, self.rate_hz = p.bias_tau_s, p.rate_hz
        self._bias_m, self._noise_m, self._quality, self._hdop = p.bias_sigma_m, p.white_sigma_m, p.quality, p.hdop
        self._bias = np.array([*self.rng.normal(0, self._bias_m, 2), self.rng.normal(0, 2 * self._bias_m)])

    def _step_bias(self, t: float) -> None:
        if self._t is not None:
            dt_s = max(t - self._t, 0.0)
            phi = math.exp(-dt_s / self.tau_s)
            q = math.sqrt(1 - phi * phi)
            sig = np.array([self._bias_m, self._bias_m, 2 * self._bias_m])
            self._bias = phi * self._bias + q * sig * self.rng.normal(0, 1, 3)
        self._t = t

    def error_at(self, t: float) -> tuple[np.ndarray | None, list[Degradation]]:
        """ENU error (m) at ``t``, or None during an outage; the active degradations."""
        self._step_bias(t)
        noise = np.array([*self.rng.normal(0, self._noise_m, 2), self.rng.normal(0, 2 * self._noise_m)])
        err = self._bias + noise
        active = [d for d in self.degradations if d.active(t)]
        for d in active:
            if d.kind == "outage":
                return None, active
            if d.kind == "multipath":
                ramp = min(1.0, (t - d.start_s) / 1.5, (d.end_s - t) / 1.5)
                jitter = self.rng.normal(0, 0.1 * math.hypot(*d.offset_en), 2)
                err[:2] += ramp * (np.asarray(d.offset_en) + jitter)
            elif d.kind == "drift":
                span = d.end_s - d.start_s
                grow = min(t - d.start_s, max(span - (t - d.start_s), 0.0) * 2.0)
                err[:2] += np.asarray(d.offset_en) * grow
        return err, active

    def fix_at(self, t: float, truth_enu: np.ndarray, heading_deg: float, speed_mps: float) -> tuple[GpsFix, np.ndarray | None]:
        """The receiver's epoch at ``t`` for a robot at ``truth_enu``; also its error."""
        err, active = self.error_at(t)
        utc = self.start_utc + dt.timedelta(seconds=t)
        revealed = any(d.revealed for d in active)
        lo, hi = self.profile.satellites
        sats = int(self.rng.integers(lo, hi + 1))
        hdop = float(np.clip(self.rng.normal(self._hdop, 0.12), 0.5, max(1.6, self._hdop + 0.65)))
        if revealed:
            sats = max(int(sats - self.rng.integers(3, 6)), 4)
            hdop = float(self.rng.uniform(2.2, 6.0))
        if err is None:
            fix = GpsFix(utc=utc, quality=0, satellites=int(self.rng.integers(0, 4)), hdop=99.99)
            return fix, None
        lat, lon = local_to_geodetic(truth_enu[0] + err[0], truth_enu[1] + err[1], self.datum)
        alt = self.datum.alt_m + truth_enu[2] + err[2]
        speed = max(speed_mps + self.rng.normal(0, 0.05), 0.0)
        course = (heading_deg + self.rng.normal(0, 3.0)) % 360.0 if speed > 0.3 else None
        fix = GpsFix(utc=utc, lat_deg=float(lat), lon_deg=float(lon), alt_msl_m=float(alt), geoid_sep_m=36.7,
                     quality=self._quality, satellites=sats, hdop=round(hdop, 2), pdop=round(hdop * 1.6, 2),
                     vdop=round(hdop * 1.3, 2), speed_mps=round(speed, 3), course_deg=course, mag_var_deg=-7.6)
        if self.profile.sends_gst:
            fix = self._with_gst(fix, active)
        return fix, err

    def _with_gst(self, fix: GpsFix, active: list[Degradation]) -> GpsFix:
        """The receiver's own error estimate (GST): its open-sky sigma, and during a revealed span
        the span's size as well; a hidden span leaves it as it was (the receiver does not know)."""
        per_axis = math.hypot(self._bias_m, self._noise_m) * float(self.rng.uniform(0.85, 1.15))
        for d in active:
            if d.revealed and d.kind == "multipath":
                per_axis = math.hypot(per_axis, 0.5 * math.hypot(*d.offset_en))
        lat_s, lon_s = per_axis * float(self.rng.uniform(0.9, 1.1)), per_axis * float(self.rng.uniform(0.9, 1.1))
        return dataclasses.replace(fix, rms_m=round(per_axis * 1.2, 2), sigma_lat_m=round(lat_s, 2),
                                   sigma_lon_m=round(lon_s, 2), sigma_alt_m=round(2 * per_axis, 2))


def schedule(kind: str, duration_s: float, rng: np.random.Generator, facade_normal_en=(0.0, 1.0),
             outage_s: float | None = None, profile: GpsProfile | None = None) -> list[Degradation]:
    """Degradations for a session scenario (``clear``, ``urban-canyon``, ``outage``,
    ``drift``; others get none), at the rates and sizes of ``profile`` (default: the default
    receiver). ``outage_s`` fixes the length of the first outage (s)."""
    p = profile or GpsProfile()
    out: list[Degradation] = []
    first = min(duration_s, 120.0) * rng.uniform(0.15, 0.3)  # the first span starts early enough to be seen
    if kind == "urban-canyon" and p.multipath_per_min > 0:
        t = first
        gap = p.multipath_gap_scale()
        while t < duration_s - 5:
            length = float(rng.uniform(*p.multipath_hold_s))
            size = float(rng.uniform(*p.multipath_jump_m))
            angle = math.atan2(facade_normal_en[1], facade_normal_en[0]) + rng.normal(0, 0.5)
            offset = (size * math.cos(angle) * rng.choice([-1, 1]), size * math.sin(angle) * rng.choice([-1, 1]))
            out.append(Degradation("multipath", float(t), float(min(t + length, duration_s)),
                                   bool(rng.random() < p.multipath_revealed_fraction),
                                   (float(offset[0]), float(offset[1]))))
            t += length + rng.uniform(15, 60) * gap
    elif kind == "outage" and (p.outage_per_min > 0 or outage_s is not None):
        t = first
        gap = p.outage_gap_scale() if p.outage_per_min > 0 else math.inf
        while t < duration_s - 10:
            length = float(min(rng.uniform(*p.outage_s), duration_s - t))
            if outage_s is not None and not out:
                if t + outage_s > duration_s:
                    raise ValueError(f"an outage of {outage_s:g} s from {t:.0f} s does not fit in {duration_s:g} s")
                length = float(outage_s)
            out.append(Degradation("outage", float(t), float(t + length), True))
            t += length + rng.uniform(*OUTAGE_GAP_S) * gap
    elif kind == "drift":
        t = first
        while t < duration_s - 10:
            length = float(rng.uniform(30, 120))
            rate = rng.uniform(0.1, 0.5)
            angle = rng.uniform(0, 2 * math.pi)
            out.append(Degradation("drift", float(t), float(min(t + length, duration_s)), bool(rng.random() < 0.3),
                                   (float(rate * math.cos(angle)), float(rate * math.sin(angle)))))
            t += length + rng.uniform(30, 90)
    return out
