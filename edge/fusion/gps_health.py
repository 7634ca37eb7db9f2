"""GPS health: ok, suspect, degraded or lost, from the receiver's own indicators, from the
consistency of its innovations in the filter, and from disagreement with confident vision.

Vision: GPS more than ``vision_disagree_sigma`` from a confident vision fix in two epochs
running (one confident but wrong vision fix must not condemn a good receiver).

Innovation consistency: each fix's normalised innovation squared (NIS, 2 degrees of freedom)
against the filter, before it is applied. One NIS past the filter's 99 % gate happens once in a
hundred good fixes, far too often for an alarm; GPS is degraded when the last NIS, or the sum of
the last two, passes the 99.99 % quantile of its chi-square (2 or 4 degrees of freedom): a jump
shows at once when large, over two fixes when moderate, and good fixes raise a flag about once
in 5000 epochs (under one an hour at 1 Hz) where the filter's covariance is honest.

Worse states are entered at once; better ones only after ``recover_s`` seconds of good data
without a break (hysteresis in the manner of ArduPilot's EKF3, which wants seconds of good
GPS before it trusts it again). Every transition is kept with its time and reason.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

from .chi2 import chi2_quantile

OK, SUSPECT, DEGRADED, LOST = "ok", "suspect", "degraded", "lost"
NIS_CLIP = chi2_quantile(0.99, 2)                       # 9.21: one fix's NIS counts for the scale up to this
NIS_CLIPPED_MEAN = 2.0 * (1.0 - math.exp(-NIS_CLIP / 2.0))   # a consistent filter's mean of the clipped NIS
NIS_DEAD_BAND = 1.25                                    # a mean this close to a consistent filter's: no scale
NIS_PRIOR_S = 30.0                                      # what that mean counts for before any fix (s of fixes)
RANK = {OK: 0, SUSPECT: 1, DEGRADED: 2, LOST: 3}


@dataclass
class HealthConfig:
    timeout_s: float = 2.0            # no epoch for this long: lost
    min_satellites: int = 4           # fewer: degraded
    suspect_satellites: int = 6       # fewer: suspect
    hdop_degraded: float = 5.0
    hdop_suspect: float = 2.0
    sigma_degraded_m: float = 15.0    # GST horizontal sigma
    sigma_suspect_m: float = 8.0
    nis_probability: float = 0.9999   # the last NIS past this chi-square quantile (2 dof), or the last
                                      # two summed past it (4 dof): degraded
    vision_disagree_sigma: float = 4.0  # |gps - vision| / combined sigma above this, two fixes running: degraded
    recover_s: float = 5.0
    reanchor_s: float = 10.0          # degraded on innovations alone this long, with nothing else placing the
                                      # filter: the loop re-anchors on GPS (its dead reckoning is no referee)
    reanchor_measured_s: float = 60.0  # ... this long where visual odometry measured the motion all along (a
                                      # measured dead reckoning's sigma is honest: it referees for longer)
    nis_adapt_tau_s: float = 300.0    # the mean NIS of the fixes that passed over about this long scales the
                                      # filter's GPS model (a receiver noisier than its preset says; 0: off)
    nis_scale_max: float = 4.0        # ... by at most this factor


@dataclass
class Transition:
    t: float
    old: str
    new: str
    reason: str


@dataclass
class GpsEpoch:
    """What one GPS epoch says about itself (None where the receiver does not say)."""

    t: float
    fix_quality: int                  # GGA quality: 0 none, 1 GPS, 2 DGPS, 4/5 RTK, 6 dead reckoning
    satellites: int | None = None
    hdop: float | None = None
    sigma_m: float | None = None      # GST: sqrt of the mean of the lat and lon variances
    rmc_valid: bool | None = None


def _receiver(e: GpsEpoch, min_satellites: int, max_hdop: float, max_sigma_m: float) -> str | None:
    """Why the receiver's own indicators fall short of these limits, or None."""
    if e.satellites is not None and e.satellites < min_satellites:
        return f"{e.satellites} satellites"
    if e.hdop is not None and e.hdop > max_hdop:
        return f"HDOP {e.hdop:.1f}"
    if e.sigma_m is not None and e.sigma_m > max_sigma_m:
        return f"GST sigma {e.sigma_m:.1f} m"
    return None


@dataclass
class GpsHealth:
    config: HealthConfig = field(default_factory=HealthConfig)

    def __post_init__(self):
        self.state = LOST
        self.transitions: list[Transition] = []
        self._nis: deque = deque(maxlen=2)
        self._verdict_by_nis = False
        self.nis_degraded_since: float | None = None   # degraded on innovations alone, since (s)
        self._disagree: deque = deque(maxlen=2)     # one wrong but confident vision fix is no proof
        self._good_since: float | None = None
        self._last_t: float | None = None
        self._nis_mean = NIS_CLIPPED_MEAN            # the passing fixes' mean NIS (clipped; EWMA from its prior)
        self._nis_seen_s = 0.0                       # how long the mean has learned (s)

    def assess(self, epoch: GpsEpoch, nis: float | None = None,
               vision_disagreement_sigma: float | None = None) -> str:
        """The state after ``epoch``; ``nis``: the fix's normalised innovation squared against the
        filter (2 degrees of freedom), None where the filter could not test it;
        ``vision_disagreement_sigma``: |GPS - vision| over their combined sigma, when a
        confident vision fix is at hand."""
        if nis is not None:
            self._nis.append(float(nis))
        self._disagree.append(vision_disagreement_sigma)
        verdict, reason = self._verdict(epoch, vision_disagreement_sigma)
        if nis is not None and verdict in (OK, SUSPECT):
            self._learn_scale(epoch.t, float(nis))
        self._last_t = epoch.t
        return self._move(epoch.t, verdict, reason)

    @property
    def nis_seen_s(self) -> float:
        """How long (s of trusted fixes) the scale has learned."""
        return self._nis_seen_s

    @property
    def nis_scale(self) -> float:
        """How much noisier than its configuration says the receiver has been (1: as configured):
        the mean NIS of the fixes that passed the tests over ``nis_adapt_tau_s``, each taken at the
        scale it was computed under, against a consistent filter's; past a 25 % dead band, at most
        ``nis_scale_max``. The caller applies it to the filter's GPS model (each fix's noise and
        the bias process's variance, :attr:`~.ekf.FusionFilter.gps_scale`) before the next fix's
        NIS is computed, so the NIS the tests see is against a filter that knows the receiver's
        actual scatter: a noisier receiver raises alarms at a matched one's rate, and its fixes
        are weighed as what they are. The scale's fixed point is a consistent filter."""
        c = self.config
        if c.nis_adapt_tau_s <= 0:
            return 1.0
        ratio = self._nis_mean / NIS_CLIPPED_MEAN
        return 1.0 if ratio <= NIS_DEAD_BAND else min(ratio, c.nis_scale_max)

    def _learn_scale(self, t: float, nis: float) -> None:
        c = self.config
        if c.nis_adapt_tau_s <= 0:
            return
        # a fix counts for the time since the last epoch, but never for more than timeout_s: the first
        # fix after a silence must not move the scale alone (multipath is likeliest just then)
        dt = 1.0 if self._last_t is None else min(max(t - self._last_t, 0.0), c.timeout_s)
        self._nis_seen_s += dt
        # a running mean until the window is full (the prior counts for NIS_PRIOR_S), then the EWMA;
        # a fix's NIS was computed against the filter at the current scale: times the scale, it is
        # what the filter at scale 1 would have seen (S grows with the scale), clipped so that a
        # jump the tests let through counts only so far
        a = max(1.0 - math.exp(-dt / c.nis_adapt_tau_s), dt / (self._nis_seen_s + NIS_PRIOR_S))
        scaled = min(nis, NIS_CLIP) * self.nis_scale
        self._nis_mean += a * (scaled - self._nis_mean)

    def tick(self, t: float) -> str:
        """Called without an epoch (e.g. every filter step): lost after ``timeout_s`` of silence."""
        if self._last_t is not None and t - self._last_t > self.config.timeout_s and self.state != LOST:
            return self._move(t, LOST, f"no GPS epoch for {t - self._last_t:.1f} s")
        return self.state

    def _verdict(self, e: GpsEpoch, vision: float | None) -> tuple[str, str]:
        c = self.config
        self._verdict_by_nis = False
        if e.fix_quality == 0 or e.fix_quality == 6 or e.rmc_valid is False:
            return LOST, "no fix" if e.fix_quality != 6 else "the receiver is dead reckoning"
        bad = _receiver(e, c.min_satellites, c.hdop_degraded, c.sigma_degraded_m)
        if bad:
            return DEGRADED, bad
        marginal = _receiver(e, c.suspect_satellites, c.hdop_suspect, c.sigma_suspect_m)
        recent = list(self._nis)
        for k in (1, 2):
            limit = chi2_quantile(c.nis_probability, 2 * k)
            if len(recent) >= k and sum(recent[-k:]) > limit:
                which = "the last fix" if k == 1 else f"the last {k} fixes"
                # "on innovations alone" only where the receiver's own indicators are clean: one that
                # shows a marginal HDOP, few satellites or a wide GST doubts itself (a revealed
                # multipath), and the filter is not the only witness against it
                self._verdict_by_nis = marginal is None
                return DEGRADED, f"innovations of {which} inconsistent with the filter (NIS {sum(recent[-k:]):.0f})" \
                    + (f", {marginal}" if marginal else "")
        limit = c.vision_disagree_sigma
        if len(self._disagree) == 2 and all(d is not None and d > limit for d in self._disagree):
            return DEGRADED, f"{vision:.1f} sigma from confident vision, two fixes running"
        if marginal:
            return SUSPECT, marginal
        return OK, "good"

    def _move(self, t: float, verdict: str, reason: str) -> str:
        if RANK[verdict] >= RANK[self.state]:          # as bad or worse: at once
            self._good_since = None
            if verdict != self.state:
                self._set(t, verdict, reason)
            elif verdict == DEGRADED:
                # still degraded: "on innovations alone, since" follows this epoch's reason. After a
                # re-anchor (forget_innovations) a fresh dispute starts its own clock; before, it
                # never did, and a filter re-anchored on a jumped fix stayed there while the GPS
                # came back (the jump's end read as a new inconsistency, never as a new dispute)
                if not self._verdict_by_nis:
                    self.nis_degraded_since = None
                elif self.nis_degraded_since is None:
                    self.nis_degraded_since = t
            return self.state
        # better than now: only after recover_s of better data without a break
        if self._good_since is None:
            self._good_since = t
        if t - self._good_since >= self.config.recover_s:
            self._set(t, verdict, f"{reason} for {t - self._good_since:.1f} s")
            self._good_since = None
        return self.state

    def _set(self, t: float, new: str, reason: str) -> None:
        self.transitions.append(Transition(t, self.state, new, reason))
        self.state = new
        self.nis_degraded_since = t if new == DEGRADED and self._verdict_by_nis else None

    def forget_innovations(self) -> None:
        """Clear the innovation history (the filter was re-anchored: old innovations say nothing)."""
        self._nis.clear()
        self._verdict_by_nis = False
        self.nis_degraded_since = None

    @property
    def trusted(self) -> bool:
        """Whether the filter should use GPS now (ok or suspect)."""
        return RANK[self.state] <= RANK[SUSPECT]
