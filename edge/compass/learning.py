"""In-motion compass learning: heading errors that a calibration at rest cannot see, learned
against GPS course while the robot drives straight on trusted GPS, and taken off each reading.

This is ArduPilot's idea of learning compass offsets in flight (COMPASS_LEARN), kept to the
heading. For a level robot the error of the compass's true heading against the course over
ground, in degrees, is modelled as

    e = c + a sin(psi) + b cos(psi) + s (p sin(psi) + q cos(psi))

where psi is the robot's true heading (deg) and s the speed (m/s). Both the fit and a
correction take psi from the compass: psi = reading - e(psi), solved by fixed-point iteration
(it converges while the error changes by less than a degree per degree of heading, that is,
for any error under 57 deg). The fit must not take psi from the course: the course's noise is
in the residual too, so the sine and cosine of a noisy course "explain" it (errors in the
variables: on one street, 3 deg of course noise fitted as a 30 deg once-per-turn term).
- c: a constant offset (a mounting yaw, or the declination set wrong);
- a, b: a hard-iron residue (a calibration grown stale). It swings the heading once per turn;
- p, q: a field fixed in the robot's frame that grows with the speed: the motors' current.

Where does the model come from? A horizontal field k fixed in the robot's frame (x forward,
y left), added to the earth's horizontal field H, moves a heading psi by
(k_y cos psi - k_x sin psi) / H radians, for |k| much smaller than H.

The fit is recursive least squares with exponential forgetting (``memory_s``), so a drifting
offset is followed. A correction is applied only once the fit is certain at the reading's own
(psi, s): a predicted one-sigma of at most ``apply_below_deg``. Until then readings pass
unchanged. Tilt errors (kerbs, slopes) are zero-mean and change within seconds: nothing here
learns them, and the heading's error budget carries them (:func:`tilt_heading_sigma_deg`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..angles import wrap_180

FULL_SPEED_MPS = 1.5        # the motor term is reported at this speed
MIN_RESIDUAL_SIGMA_DEG = 1.0    # pairs are weighted by their measured spread, never as if surer than this


def regressors(heading_deg: float, speed_mps: float) -> np.ndarray:
    """The model's regressors at a true heading (deg) and a speed (m/s): [1, sin, cos, s sin, s cos]."""
    psi = math.radians(heading_deg)
    s, c = math.sin(psi), math.cos(psi)
    return np.array([1.0, s, c, speed_mps * s, speed_mps * c])


def tilt_heading_sigma_deg(tilt_sigma_deg: float, inclination_deg: float) -> float:
    """The heading error (deg, one sigma) of a level-assumed compass on a platform that rolls and
    pitches by ``tilt_sigma_deg`` each (one sigma), where the field dips by ``inclination_deg``.
    A tilt about an axis perpendicular to the horizontal field moves the heading by up to
    tan(inclination) times the tilt. Roll and pitch share that worst case between them as the
    heading turns, so the per-axis tilt times tan(inclination) is the error's sigma (small angles)."""
    return abs(math.tan(math.radians(inclination_deg))) * tilt_sigma_deg


@dataclass
class LearningConfig:
    memory_s: float = 600.0         # forgetting time constant (s of learning samples)
    min_speed_mps: float = 0.8      # learn only while moving at least this fast (course is noisy when slow)
    max_yaw_rate_dps: float = 5.0   # ... and driving straight (a turn lags the course)
    max_residual_deg: float = 30.0  # a residual beyond this is not a compass error (a bad course): skipped
    apply_below_deg: float = 1.0    # correct a reading once the predicted correction's sigma is this small
    min_samples: int = 60


class CompassLearning:
    """The fit and its corrections; times are the loop's (s), headings degrees.

    The fit is kept in information form: the data's A = sum of x x' and b = sum of x e, both
    forgotten as exp(-dt / memory_s), weighted by the residuals' measured spread (at least
    ``MIN_RESIDUAL_SIGMA_DEG``), and a prior of ``prior_deg`` (absolute degrees) on each
    coefficient. A term that the drive does not excite then stays near its prior and keeps the
    prior's uncertainty, instead of winding up or looking certain. An example: along one
    street only two headings are driven, so the once-per-turn term and the motor term cannot
    be told apart. Their sum at the driven headings and speed is still known, and that sum is
    the correction that matters there. (The prior was once in units of the residual's spread:
    a quiet course made the undriven terms look certain, and a level compass on one street
    was reported to have a motor field of 25 deg.)
    """

    def __init__(self, config: LearningConfig | None = None, prior_deg: float = 10.0):
        self.config = config or LearningConfig()
        self.a0 = np.eye(5) / prior_deg ** 2              # the prior's information (1/deg^2)
        self.a = np.zeros((5, 5))            # the data's, unweighted
        self._p = np.linalg.inv(self.a0)     # the fit's covariance (deg^2), kept with A: every correction reads it
        self.b = np.zeros(5)
        self.theta = np.zeros(5)
        self.samples = 0
        self.skipped = 0
        self._sq = 0.0                       # the forgetting-weighted sum of squared residuals (after the fit)
        self._w = 0.0                        # ... and of weights
        self._last_t: float | None = None

    @property
    def p(self) -> np.ndarray:
        """The fit's covariance (deg^2 per coefficient's unit)."""
        return self._p

    @property
    def residual_sigma_deg(self) -> float:
        """The spread of the fit's residuals (deg): the course noise and the tilt errors."""
        return math.sqrt(self._sq / self._w) if self._w > 0 else math.inf

    def _weight_sigma_deg(self) -> float:
        """The sigma a pair is weighted with: the residuals' spread, floored; before any: 4 deg."""
        return max(self.residual_sigma_deg, MIN_RESIDUAL_SIGMA_DEG) if self._w > 0 else 4.0

    def learn(self, t: float, compass_true_deg: float, course_deg: float, speed_mps: float,
              yaw_rate_dps: float, any_speed: bool = False) -> bool:
        """One pair of the compass's true heading and a reference heading at the same time (the
        GPS course; or, with ``any_speed``, a heading that needs no motion, as a map's pose
        gives); whether it was learned (moving fast enough unless ``any_speed``, straight enough,
        a residual that is a compass error)."""
        c = self.config
        residual = float(wrap_180(compass_true_deg - course_deg))
        if (speed_mps < c.min_speed_mps and not any_speed) or abs(yaw_rate_dps) > c.max_yaw_rate_dps:
            return False
        if abs(residual) > c.max_residual_deg:
            self.skipped += 1
            return False
        lam = 1.0 if self._last_t is None else math.exp(-max(t - self._last_t, 0.0) / c.memory_s)
        self._last_t = t
        x = regressors(self._true_heading_deg(compass_true_deg, speed_mps), speed_mps)
        self.a = lam * self.a + np.outer(x, x)
        self.b = lam * self.b + x * residual
        w = self._weight_sigma_deg() ** -2
        self._p = np.linalg.inv(self.a0 + w * self.a)
        self.theta = self._p @ (w * self.b)
        self._sq = lam * self._sq + float(residual - x @ self.theta) ** 2
        self._w = lam * self._w + 1.0
        self.samples += 1
        return True

    def error_deg(self, heading_deg: float, speed_mps: float) -> tuple[float, float]:
        """The learned error at a true heading and a speed, and its sigma (deg)."""
        x = regressors(heading_deg, speed_mps)
        return float(x @ self.theta), math.sqrt(max(float(x @ self._p @ x), 0.0))

    @property
    def ready(self) -> bool:
        """Whether enough pairs were learned for any correction."""
        return self.samples >= self.config.min_samples

    def _true_heading_deg(self, reading_true_deg: float, speed_mps: float) -> float:
        """psi = reading - e(psi), by fixed-point iteration from the reading."""
        heading = reading_true_deg
        for _ in range(4):
            heading = reading_true_deg - self.error_deg(heading, speed_mps)[0]
        return heading

    def correction_deg(self, reading_true_deg: float, speed_mps: float) -> float:
        """What to take off a reading (deg): once the fit is certain here, the learned error shrunk
        by e^2 / (e^2 + (2 sigma)^2). An error well above its sigma is taken off whole, and one
        within the noise hardly at all, so a good compass is left as it is. Before that: 0."""
        if not self.ready:
            return 0.0
        speed = max(speed_mps, 0.0)
        error, sigma = self.error_deg(self._true_heading_deg(reading_true_deg, speed), speed)
        if not sigma <= self.config.apply_below_deg:
            return 0.0
        return error * error * error / (error * error + 4.0 * sigma * sigma) if error else 0.0

    def motor_deg_at_full_speed(self) -> float:
        """The amplitude of the learned motor term at 1.5 m/s (deg)."""
        return float(math.hypot(self.theta[3], self.theta[4]) * FULL_SPEED_MPS)

    def motor_sigma_deg_at_full_speed(self) -> float:
        """One sigma of that amplitude (deg): large where the drive cannot tell the motor term from
        the once-per-turn one (one street, one speed)."""
        return float(math.sqrt(max(np.trace(self._p[3:, 3:]) / 2.0, 0.0)) * FULL_SPEED_MPS)

    def motor_field_found(self, limit_deg: float) -> bool:
        """Whether the motor term is over ``limit_deg`` at full speed, and three of its sigmas clear of zero."""
        if not self.ready:
            return False
        motor = self.motor_deg_at_full_speed()
        return motor > limit_deg and motor > 3.0 * self.motor_sigma_deg_at_full_speed()

    def hard_iron_deg(self) -> float:
        """The amplitude of the learned once-per-turn term (deg)."""
        return float(math.hypot(self.theta[1], self.theta[2]))

    def summary(self) -> dict:
        return {"samples": self.samples, "skipped": self.skipped, "offset_deg": round(float(self.theta[0]), 2),
                "hard_iron_deg": round(self.hard_iron_deg(), 2),
                "motor_deg_at_1_5_mps": round(self.motor_deg_at_full_speed(), 2),
                "motor_sigma_deg_at_1_5_mps": round(self.motor_sigma_deg_at_full_speed(), 2) if self._w else None,
                "residual_sigma_deg": round(self.residual_sigma_deg, 2) if self._w else None}
