"""The heart of the loop: sensor data in, in time order, a fused fix out. The same object runs
on the robot (fed by the source threads) and in replay (fed from a session), so what replay
measures is what the robot does.

Frames: positions in the local ENU frame of the vision suite's datum (the surveyed map's),
metres; headings true, degrees clockwise from north. GPS fixes come in WGS84 and are placed
in that frame; vision estimates are in it already.

Per sensor:
- GPS: the receiver's indicators and the filter's consistency test (the NIS of the fix,
  computed before it is applied) and the disagreement with a confident vision fix go to the
  health monitor first; only a trusted receiver (ok or suspect) updates the filter, with its
  position (sigma from GST, else HDOP x UERE) and, while moving, its speed and course.
- Compass: calibrated true headings, averaged to ``update_hz``; the field's magnitude and the
  gate feed the compass monitor; a disturbed compass is left out.
- Vision: the configured method's estimate with its predicted sigma (scaled for the
  correlation of consecutive frames), when that sigma is below ``max_sigma_m``; gated like
  everything else. A fix that no landmark confirmed (place recognition alone: along a street,
  views 10-20 m apart look alike, and such fixes run 10-30 m off for seconds together) is left
  out unless ``use_unverified``; then with a sigma of at least ``unverified_sigma_floor_m`` and
  only while the filter is less certain than ``unverified_below_sigma_m``. Where GPS is not
  trusted and ``reset_after`` landmark-confirmed fixes within ``reset_window_s`` that agree
  with one another are refused by the gate, the filter has lost its way: it is moved onto
  vision, and the reset is counted and published.
"""

from __future__ import annotations

import math
from collections import Counter, deque
from dataclasses import dataclass, field, replace

import numpy as np

from firmware_bridge.nmea.fix import GpsFix

from ..angles import circular_mean_deg
from ..fusion.compass_health import CompassHealth, CompassHealthConfig
from ..fusion.ekf import FusionEKF
from ..fusion.gps_health import GpsEpoch, GpsHealth
from ..fusion.measurements import gps_sigma_m
from ..geodesy import Datum, geodetic_to_enu
from .config import LoopConfig

CONTRIBUTION_WINDOW_S = 2.0   # a sensor counts as feeding the fix if it updated the filter this recently


@dataclass
class FusedState:
    """The filter's fix at time ``t`` (s, the loop's clock)."""

    t: float
    east_m: float
    north_m: float
    heading_deg: float
    cov_en: np.ndarray
    heading_sigma_deg: float
    speed_mps: float
    gps_state: str
    compass_state: str
    mode: str                         # gps+vision, gps, vision, dead-reckoning, none
    initialised: bool

    @property
    def sigma_m(self) -> float:
        return math.sqrt(max(0.5 * float(np.trace(self.cov_en)), 0.0))


@dataclass
class HealthEvent:
    t: float
    sensor: str
    old: str
    new: str
    reason: str

    def to_json(self) -> dict:
        return dict(self.__dict__)


@dataclass
class FusionCore:
    datum: Datum
    config: LoopConfig = field(default_factory=LoopConfig)

    def __post_init__(self):
        self.filter = FusionEKF(self.config.filter)
        self.gps_health = GpsHealth(self.config.health)
        c = self.config.compass
        self.compass_health = CompassHealth(CompassHealthConfig(field_tolerance=c.field_tolerance,
                                                                recover_s=c.recover_s))
        self.initialised = False
        self.heading_known = False
        self.events: list[HealthEvent] = []
        self.counts: Counter = Counter()
        self.last_update: dict[str, float] = {}
        self.last_gps: GpsFix | None = None
        self._gga_tod = None                    # the time of day of the last GGA taken early
        self._gga_accepted = False
        self.last_compass: tuple[float, float] | None = None   # (t, true heading deg) of a trusted reading
        self._compass_buf: list[float] = []
        self._compass_next: float | None = None
        self._compass_refused = 0
        self._vision_last: tuple[float, float, float, float] | None = None   # t, e, n, sigma (accepted)
        self._refused: deque = deque(maxlen=max(self.config.vision.reset_after, 1))   # refused confirmed fixes
        self._seen_gps_transitions = 0
        self._seen_compass_transitions = 0

    # -- time ---------------------------------------------------------------------------------
    def tick(self, t: float) -> None:
        """Advance the monitors' clocks (GPS silence becomes 'lost')."""
        self.gps_health.tick(t)
        self._log_transitions()

    def _log_transitions(self) -> None:
        for tr in self.gps_health.transitions[self._seen_gps_transitions:]:
            self.events.append(HealthEvent(tr.t, "gps", tr.old, tr.new, tr.reason))
        self._seen_gps_transitions = len(self.gps_health.transitions)
        for t, old, new, reason in self.compass_health.transitions[self._seen_compass_transitions:]:
            self.events.append(HealthEvent(t, "compass", old, new, reason))
        self._seen_compass_transitions = len(self.compass_health.transitions)

    # -- GPS ----------------------------------------------------------------------------------
    def on_gga(self, t_arrival: float, gga) -> None:
        """A GGA sentence the moment it arrives (``gps.early_gga``): its position and the
        receiver's indicators go to the monitor and the filter at once, without the rest of the
        epoch (at 4800 baud the epoch completes about 0.6 s later); the epoch's speed and course
        follow in :meth:`on_gps`."""
        fix = GpsFix(time_of_day=gga.time, lat_deg=gga.lat_deg, lon_deg=gga.lon_deg, alt_msl_m=gga.alt_msl_m,
                     geoid_sep_m=gga.geoid_sep_m, quality=gga.quality, satellites=gga.satellites, hdop=gga.hdop,
                     t_mono=gga.t_mono, talker=gga.talker, sentence_types=("GGA",))
        self._gga_tod = gga.time
        self._gga_accepted = self._position(t_arrival, fix)

    def on_gps(self, t_arrival: float, fix: GpsFix) -> None:
        """One receiver epoch that was complete at ``t_arrival`` (the loop's clock). Its time of
        validity is its first sentence's arrival (``fix.t_mono``, same clock) less
        ``gps.latency_s``; the filter takes it as a late measurement of that time. Where its GGA
        went in already (:meth:`on_gga`), only its speed and course are left to use."""
        self.counts["gps_epochs"] += 1
        early = self.config.gps.early_gga and fix.time_of_day is not None and fix.time_of_day == self._gga_tod
        if early:
            if fix.has_fix:
                self.last_gps = fix
            accepted = self._gga_accepted
        else:
            accepted = self._position(t_arrival, fix)
        if accepted:
            self._velocity(t_arrival, fix)

    def _position(self, t_arrival: float, fix: GpsFix) -> bool:
        """The monitor's verdict on a fix, and its position into the filter where GPS is trusted;
        whether the filter took it."""
        g = self.config.gps
        t = (fix.t_mono if fix.t_mono is not None else t_arrival) - g.latency_s
        gst = None
        if fix.sigma_lat_m is not None and fix.sigma_lon_m is not None:
            gst = math.sqrt(0.5 * (fix.sigma_lat_m ** 2 + fix.sigma_lon_m ** 2))
        # the monitor runs on arrival time: a transition is stamped when the loop could know it
        epoch = GpsEpoch(t_arrival, fix.quality if fix.quality is not None else (1 if fix.has_fix else 0), fix.satellites,
                         fix.hdop, gst, None if fix.rmc_status is None else fix.rmc_status == "A")
        if not fix.has_fix:
            self.gps_health.assess(epoch)
            self._log_transitions()
            return False
        self.last_gps = fix
        e, n, _ = geodetic_to_enu(fix.lat_deg, fix.lon_deg, self.datum.alt_m, self.datum)
        e, n = float(e), float(n)
        sigma = gps_sigma_m(fix.sigma_lat_m, fix.sigma_lon_m, fix.hdop, g.uere_m) or g.uere_m
        if not self.initialised:
            verdict = self.gps_health.assess(epoch)
            self._log_transitions()
            if verdict != "lost" and verdict != "degraded":
                compass = self.last_compass if self.last_compass is not None and t - self.last_compass[0] < 1.0 else None
                self.filter.initialise(t, e, n, sigma, *((compass[1], self.config.compass.sigma_deg) if compass else ()))
                self.initialised = True
                self.heading_known = compass is not None
                self.counts["initialised_by_gps"] += 1
            return False
        test = self.filter.update_gps(t, e, n, sigma, apply=False)
        disagreement = None
        if self._vision_last is not None and t - self._vision_last[0] <= 1.0:
            _, ve, vn, vs = self._vision_last
            disagreement = math.hypot(e - ve, n - vn) / math.hypot(sigma, vs)
        self.gps_health.assess(epoch, nis=test.nis if np.isfinite(test.nis) else None,
                               vision_disagreement_sigma=disagreement)
        self._log_transitions()
        if not self.gps_health.trusted:
            self.counts["gps_left_out"] += 1
            return False
        if not self.filter.update_gps(t, e, n, sigma).accepted:
            return False                                 # a refused position: its velocity is suspect too
        self.last_update["gps"] = t
        return True

    def _velocity(self, t_arrival: float, fix: GpsFix) -> None:
        g = self.config.gps
        t = (fix.t_mono if fix.t_mono is not None else t_arrival) - g.latency_s
        if fix.speed_mps is not None and fix.course_deg is not None and fix.speed_mps >= g.min_speed_mps:
            if self.filter.update_velocity(t, fix.speed_mps, fix.course_deg, g.speed_sigma_mps,
                                           g.course_sigma_deg).accepted:
                self.heading_known = True
        elif fix.speed_mps is not None:                 # slow or stopped: the speed, not the course
            self.filter.update_speed(t, fix.speed_mps, g.speed_sigma_mps)

    # -- compass ------------------------------------------------------------------------------
    def on_compass(self, t: float, heading_true_deg: float, field_ut: float | None = None) -> None:
        """One calibrated compass reading (true heading) and its field magnitude (uT)."""
        if field_ut is not None:
            self.compass_health.field(t, field_ut)
        c = self.config.compass
        self._compass_buf.append(heading_true_deg)
        if self.compass_health.trusted:
            self.last_compass = (t, heading_true_deg)
        if self._compass_next is None:
            self._compass_next = t
        if t < self._compass_next:
            return
        self._compass_next = t + 1.0 / c.update_hz
        heading = circular_mean_deg(np.array(self._compass_buf))
        self._compass_buf.clear()
        if not self.initialised:
            return
        # the compass's headings are judged against the filter's only while another sensor (GPS
        # course, vision) has confirmed the filter's heading lately
        confirmed = any(t - self.last_update.get(k, -1e9) <= CONTRIBUTION_WINDOW_S for k in ("gps", "vision"))
        if self.heading_known and confirmed and self.filter.heading_sigma_deg < 3.0 * c.sigma_deg:
            test = self.filter.update_heading(t, heading, c.sigma_deg, apply=False)
            self.compass_health.gate(t, not test.accepted)
        self._log_transitions()
        if not self.compass_health.trusted:
            self.counts["compass_left_out"] += 1
            return
        if not self.heading_known:
            self._set_heading(t, heading, c.sigma_deg)
            return
        if self.filter.update_heading(t, heading, c.sigma_deg).accepted:
            self.last_update["compass"] = t
            self._compass_refused = 0
            return
        # a normal field, nothing else confirming the filter's heading, and the compass refused
        # again and again: the filter lost the heading (a fast turn it did not follow)
        self._compass_refused += 1
        if self._compass_refused >= 5 and not confirmed:
            self._set_heading(t, heading, c.sigma_deg)
            self.counts["heading_resets"] += 1
            self._compass_refused = 0

    def _set_heading(self, t: float, heading_deg: float, sigma_deg: float) -> None:
        self.filter.predict_to(t)
        x, p = self.filter.ekf.x, self.filter.ekf.P
        x[2] = math.radians(heading_deg)
        p[2, :] = 0.0
        p[:, 2] = 0.0
        p[2, 2] = math.radians(sigma_deg) ** 2
        self.heading_known = True

    # -- vision -------------------------------------------------------------------------------
    def on_vision(self, t_frame: float, estimate) -> None:
        """The fused method's estimate (an :class:`~edge.localization.suite.Estimate`) of the frame
        taken at ``t_frame`` (applied late, as the filter's lag allows)."""
        v = self.config.vision
        if estimate is None or estimate.sigma_m is None:
            return
        self.counts["vision_fixes"] += 1
        if estimate.sigma_m > v.max_sigma_m:
            self.counts["vision_too_uncertain"] += 1
            return
        sigma = max(estimate.sigma_m * v.sigma_scale, v.min_sigma_m)
        verified = "geometric" in estimate.source       # landmarks confirmed it
        if not verified:
            if not v.use_unverified or (self.initialised and self.filter.position_sigma_m < v.unverified_below_sigma_m):
                self.counts["vision_unverified_not_needed"] += 1
                return
            sigma = max(sigma, v.unverified_sigma_floor_m)
        estimate = replace(estimate, sigma_m=sigma, sigma_heading_deg=estimate.sigma_heading_deg * v.sigma_scale)
        if not self.initialised:
            heading, sigma = estimate.heading_deg, estimate.sigma_heading_deg
            if self.last_compass is not None and t_frame - self.last_compass[0] < 1.0:
                heading, sigma = self.last_compass[1], self.config.compass.sigma_deg   # the compass knows better
            self.filter.initialise(t_frame, estimate.east_m, estimate.north_m, estimate.sigma_m, heading, sigma)
            self.initialised = self.heading_known = True
            self.counts["initialised_by_vision"] += 1
            return
        res = self.filter.update_pose(t_frame, estimate.east_m, estimate.north_m, estimate.heading_deg,
                                      estimate.sigma_m, estimate.sigma_heading_deg)
        if res.accepted:
            if verified:
                self._refused.clear()
            self.last_update["vision"] = t_frame
            self._vision_last = (t_frame, estimate.east_m, estimate.north_m, estimate.sigma_m)
            self.heading_known = True
            return
        if (res.late and res.reason == "too late") or not verified:
            return
        self._refused.append((t_frame, estimate.east_m, estimate.north_m, estimate.sigma_m, estimate.heading_deg,
                              estimate.sigma_heading_deg))
        while self._refused and t_frame - self._refused[0][0] > v.reset_window_s:
            self._refused.popleft()
        if len(self._refused) >= v.reset_after and not self.gps_health.trusted and self._refused_agree():
            t, e, n, s, h, sh = self._refused[-1]
            self.filter.initialise(t, e, n, s, h, sh)     # at the fix's own time; predicted on from there
            self.counts["vision_resets"] += 1
            self.events.append(HealthEvent(self.filter.t, "filter", "lost", "vision",
                                           f"{len(self._refused)} consistent vision fixes refused: moved onto vision"))
            self._refused.clear()

    def _refused_agree(self) -> bool:
        """Whether the refused vision fixes tell one story: each within 3 sigma (plus 1.5 m/s of
        motion) of the one before."""
        r = list(self._refused)
        for a, b in zip(r, r[1:]):
            reach = 3.0 * math.hypot(a[3], b[3]) + 1.5 * (b[0] - a[0])
            if math.hypot(b[1] - a[1], b[2] - a[2]) > reach:
                return False
        return True

    # -- out ----------------------------------------------------------------------------------
    def fused(self, t: float) -> FusedState:
        """The fix at ``t``: the filter predicted to it, the monitors' states, and which sensors
        fed it over the last ``CONTRIBUTION_WINDOW_S``."""
        self.tick(t)
        if self.initialised:
            self.filter.predict_to(t)
        recent = {k for k, tu in self.last_update.items() if t - tu <= CONTRIBUTION_WINDOW_S}
        if not self.initialised:
            mode = "none"
        elif "gps" in recent and "vision" in recent:
            mode = "gps+vision"
        elif "gps" in recent:
            mode = "gps"
        elif "vision" in recent:
            mode = "vision"
        else:
            mode = "dead-reckoning"
        f = self.filter
        return FusedState(t, f.east_m, f.north_m, f.heading_deg, f.position_cov, f.heading_sigma_deg,
                          f.speed_mps, self.gps_health.state, self.compass_health.state, mode, self.initialised)

    def prior(self, max_sigma_m: float = 10.0) -> tuple[float, ...] | None:
        """(east, north, sigma, heading, heading sigma) for the vision stage (the place
        shortlist, the geometric solve where place recognition finds nothing), when the filter
        knows where it is well enough; the sigma never below ``vision.prior_sigma_floor_m``, so
        that vision is not pulled onto the filter's own drift."""
        if not self.initialised:
            return None
        s = self.filter.position_sigma_m
        floor = self.config.vision.prior_sigma_floor_m
        if s > max_sigma_m:
            return None
        return (self.filter.east_m, self.filter.north_m, max(s, floor), self.filter.heading_deg,
                max(self.filter.heading_sigma_deg, 2.0))
