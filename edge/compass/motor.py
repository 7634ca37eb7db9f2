"""A motor field found at the robot's stops: the compass's heading shifts when the motors stop
and start, while the robot's heading does not.

A field fixed in the robot's frame that follows the speed (the motors' current beside the
chip) moves the compass's heading by an amount proportional to the speed. In-motion learning
(:mod:`.learning`) can tell it from a once-per-turn hard-iron residue only where headings and
speeds vary; along one street at one cruise speed it cannot. A stop can: the robot's heading is
the same just before the stop, through it, and just after it, and only the speed changes. So
the compass's reading while stopped, against its mean over the two moving spans either side,
is the motor term at the cruise speed. A robot that turned in place is left out: its two moving
spans disagree.

Each stop gives k = (moving - stopped) / speed, degrees per m/s, at the heading psi it stood
at. A field fixed in the robot's frame moves the heading by an amount that turns with the
heading (once per turn): k(psi) = p sin(psi) + q cos(psi), the speed terms of
:mod:`.learning`'s model. So (p, q) is fitted to the stops by least squares; on one street
(two opposite headings) only its component along the street is seen, and that is the part that
matters there. Tilt errors (seconds long) average down over the spans and the stops. A field is
reported where at least ``min_stops`` stops fit it three sigmas clear of none (a chi-square
test on the fit, 2 dof), and its size at the stops' headings is over ``limit_deg`` at 1.5 m/s.
Pure: fed readings and speeds, it keeps no clock of its own.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from ..angles import circular_mean_deg, wrap_180
from ..fusion.chi2 import chi2_quantile

FULL_SPEED_MPS = 1.5
CHI2_2DOF_3SIGMA = chi2_quantile(0.9973, 2)     # three sigmas, 2 dof: 11.83


@dataclass
class MotorProbeConfig:
    moving_mps: float = 0.6        # moving at least this fast: a moving span's sample
    stopped_mps: float = 0.05      # at most this fast: stopped
    span_s: float = 5.0            # each moving span, just before and just after the stop (tilt errors average)
    margin_s: float = 1.0          # the stop's first and last second are left out (the speed estimate lags)
    min_stop_s: float = 2.0        # a stop shorter than this (after the margins) says nothing
    restart_within_s: float = 10.0  # the moving span after the stop must begin within this
    max_turn_deg: float = 6.0      # the moving spans before and after disagree by more: it turned in place
    min_stops: int = 4
    min_sigma_deg_per_mps: float = 3.0   # each stop's k is never taken as surer than this: a 2.5 deg tilt
                                         # error with 2 s correlation leaves about 2.4 per stop (a few stops'
                                         # spread understates a tilting platform's)


@dataclass
class MotorFieldProbe:
    config: MotorProbeConfig = field(default_factory=MotorProbeConfig)

    def __post_init__(self):
        self.k: list[float] = []            # degrees per m/s, one per usable stop
        self.psi: list[float] = []          # the heading it stood at (deg, the compass's magnetic)
        self.left_out = {"turned": 0, "short": 0, "no_restart": 0}
        self._before: deque = deque()        # (t, deg, speed) of the newest moving span
        self._stop: list[tuple[float, float]] = []            # (t, deg) while stopped
        self._after: list[tuple[float, float, float]] = []
        self._phase = "moving"               # moving, stopped, restarting

    def feed(self, t: float, magnetic_deg: float, speed_mps: float) -> bool:
        """One raw compass reading (deg, magnetic) with the robot's speed (m/s) at ``t`` (s);
        True where it completed a stop's measurement."""
        c = self.config
        moving, stopped = speed_mps >= c.moving_mps, speed_mps <= c.stopped_mps
        if self._phase == "moving":
            if moving:
                self._before.append((t, magnetic_deg, speed_mps))
                while self._before and self._before[0][0] < t - c.span_s:
                    self._before.popleft()
            elif stopped and self._before and self._before[-1][0] - self._before[0][0] >= 0.8 * c.span_s \
                    and t - self._before[-1][0] <= c.restart_within_s:
                self._phase, self._stop = "stopped", [(t, magnetic_deg)]
            elif stopped:
                self._before.clear()
            return False
        if self._phase == "stopped":
            if stopped:
                self._stop.append((t, magnetic_deg))
            elif moving:
                self._phase, self._after = "restarting", [(t, magnetic_deg, speed_mps)]
            return False
        # restarting: the moving span after the stop
        if not moving:
            if stopped or t - self._after[0][0] > c.span_s:
                self._reset(t, magnetic_deg, speed_mps)
            return False
        self._after.append((t, magnetic_deg, speed_mps))
        if t - self._after[0][0] < c.span_s:
            return False
        done = self._measure()
        self._reset(t, magnetic_deg, speed_mps)
        return done

    def _reset(self, t: float, deg: float, speed: float) -> None:
        self._phase = "moving"
        self._before = deque([(t, deg, speed)] if speed >= self.config.moving_mps else [])
        self._stop, self._after = [], []

    def _measure(self) -> bool:
        c = self.config
        t0, t1 = self._stop[0][0] + c.margin_s, self._stop[-1][0] - c.margin_s
        still = [d for t, d in self._stop if t0 <= t <= t1]
        if t1 - t0 < c.min_stop_s or not still:
            self.left_out["short"] += 1
            return False
        if self._after[0][0] - self._stop[-1][0] > c.restart_within_s:
            self.left_out["no_restart"] += 1
            return False
        before = circular_mean_deg([d for _, d, _ in self._before])
        after = circular_mean_deg([d for _, d, _ in self._after])
        if abs(wrap_180(after - before)) > c.max_turn_deg:
            self.left_out["turned"] += 1
            return False
        moving = before + 0.5 * float(wrap_180(after - before))
        speed = float(np.mean([s for _, _, s in self._before] + [s for _, _, s in self._after]))
        self.k.append(float(wrap_180(moving - circular_mean_deg(still))) / speed)
        self.psi.append(float(moving) % 360.0)
        return True

    # -- the verdict ----------------------------------------------------------------------------
    def _fit(self) -> tuple[np.ndarray, np.ndarray, float] | None:
        """(theta = (p, q) deg per m/s, X, sigma of one stop's k) by least squares; None before 2 stops."""
        if len(self.k) < 2:
            return None
        psi = np.radians(self.psi)
        x = np.column_stack([np.sin(psi), np.cos(psi)])
        k = np.asarray(self.k)
        theta = np.linalg.lstsq(x, k, rcond=None)[0]
        dof = len(k) - np.linalg.matrix_rank(x)
        rss = float(np.sum((k - x @ theta) ** 2))
        sigma = max(math.sqrt(rss / dof) if dof > 0 else 0.0, self.config.min_sigma_deg_per_mps)
        return theta, x, sigma

    def motor_deg_at_full_speed(self) -> float | None:
        """The fitted motor term's size at the stops' headings (rms, deg at 1.5 m/s)."""
        fit = self._fit()
        if fit is None:
            return None
        theta, x, _ = fit
        return float(np.sqrt(np.mean((x @ theta) ** 2))) * FULL_SPEED_MPS

    def sigma_deg_at_full_speed(self) -> float | None:
        """One stop's sigma scaled to the fit (deg at 1.5 m/s): sigma / sqrt(stops)."""
        fit = self._fit()
        return None if fit is None else fit[2] / math.sqrt(len(self.k)) * FULL_SPEED_MPS

    def found(self, limit_deg: float) -> bool:
        """Whether the stops show a motor field over ``limit_deg`` at 1.5 m/s, three sigmas clear."""
        if len(self.k) < self.config.min_stops:
            return False
        theta, x, sigma = self._fit()
        chi2 = float(np.sum((x @ theta) ** 2)) / sigma ** 2      # the fit's squared size in its own sigmas
        return self.motor_deg_at_full_speed() > limit_deg and chi2 > CHI2_2DOF_3SIGMA

    def summary(self) -> dict:
        m, s = self.motor_deg_at_full_speed(), self.sigma_deg_at_full_speed()
        return {"stops": len(self.k), "left_out": dict(self.left_out),
                "motor_deg_at_1_5_mps": None if m is None else round(m, 2),
                "sigma_deg_at_1_5_mps": None if s is None else round(s, 2)}
