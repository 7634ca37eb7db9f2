"""The fusion filter (filterpy's ExtendedKalmanFilter) over :mod:`.motion`'s state, with the
measurements of the edge loop: GPS position, GPS speed and course, a true heading (the
compass through the declination), and a vision fix (position and heading with its own
covariance).

The state is the CTRV state with two more entries: the GPS receiver's slowly wandering error
(east, north, m), a first-order Gauss-Markov process (``gps_bias_sigma_m``, ``gps_bias_tau_s``).
A consumer receiver's error is mostly such a bias (atmosphere, orbits, the same multipath for
seconds), not white noise: a GPS fix is position + bias + white noise. With vision in the
filter the bias becomes observable, so a GPS jump shows as a jump of the innovation against a
small covariance instead of hiding in a wide white-noise sigma. Heading residuals are wrapped; every measurement passes a chi-square gate on its
normalised innovation (NIS) first; measurements arrive in any order and are applied in time
order where they are at most ``max_lag_s`` late (at the filter's time), dropped and counted
where later. A late measurement is compared with the state run back to its own time by the
motion model (and its noise grown by the process noise over the lag), so a GPS fix that
arrives a second after its time of validity is not read as a second of lag error.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from .motion import (
    DIM as MOTION_DIM,
)
from .motion import (
    EAST,
    HEADING,
    NORTH,
    SPEED,
    YAW_RATE,
    ctrv,
    ctrv_jacobian,
    process_noise,
    wrap_pi,
)

# chi-square quantiles at 99 % for 1, 2 and 3 degrees of freedom
CHI2_99 = {1: 6.635, 2: 9.210, 3: 11.345}
BIAS_EAST, BIAS_NORTH = MOTION_DIM, MOTION_DIM + 1
DIM = MOTION_DIM + 2
_CHI2_TABLE = {0.95: {1: 3.841, 2: 5.991, 3: 7.815}, 0.99: CHI2_99, 0.999: {1: 10.828, 2: 13.816, 3: 16.266}}


def chi2_gate(probability: float, dof: int) -> float:
    """The chi-square quantile of ``probability`` (0.95, 0.99 or 0.999) for 1-3 degrees of freedom."""
    if probability not in _CHI2_TABLE:
        raise ValueError(f"gate probability must be one of {sorted(_CHI2_TABLE)}, not {probability}")
    return _CHI2_TABLE[probability][dof]


@dataclass
class FilterConfig:
    accel_sigma_mps2: float = 0.5
    yaw_accel_sigma_radps2: float = 0.1
    gate_probability: float = 0.99        # 0.95, 0.99 or 0.999: the chi-square gate on every NIS
    max_lag_s: float = 1.5
    initial_sigma_m: float = 50.0
    initial_heading_sigma_deg: float = 180.0
    gps_bias_sigma_m: float = 3.5         # per axis, the receiver's wandering error (one sigma)
    gps_bias_tau_s: float = 60.0          # its correlation time
    gps_white_fraction: float = 0.4       # of a fix's stated sigma, the part that is white noise
    gps_white_floor_m: float = 0.5        # the least white noise of a fix (per axis)


@dataclass
class UpdateResult:
    accepted: bool
    nis: float
    late: bool = False
    reason: str = ""


@dataclass
class FusionEKF:
    config: FilterConfig = field(default_factory=FilterConfig)

    def __post_init__(self):
        self.ekf = ExtendedKalmanFilter(dim_x=DIM, dim_z=1)
        c = self.config
        self.ekf.x = np.zeros(DIM)
        self.ekf.P = np.diag([c.initial_sigma_m ** 2, c.initial_sigma_m ** 2,
                              math.radians(c.initial_heading_sigma_deg) ** 2, 4.0, 0.01,
                              c.gps_bias_sigma_m ** 2, c.gps_bias_sigma_m ** 2])
        self.t: float | None = None
        self.counts: Counter = Counter()
        self.gate = {k: chi2_gate(c.gate_probability, k) for k in (1, 2, 3)}

    def initialise(self, t: float, east_m: float, north_m: float, sigma_m: float,
                   heading_deg: float | None = None, heading_sigma_deg: float | None = None) -> None:
        """Places the filter at a first fix (or back on one after a reset): position with its
        sigma per axis (m), optionally a true heading; speed and yaw rate start at rest."""
        x = np.zeros(DIM)
        x[EAST], x[NORTH] = east_m, north_m
        p = np.diag(self.ekf.P).copy()
        p[EAST] = p[NORTH] = sigma_m ** 2
        p[SPEED], p[YAW_RATE] = 4.0, 0.01
        if heading_deg is not None:
            x[HEADING] = wrap_pi(math.radians(heading_deg))
            p[HEADING] = math.radians(heading_sigma_deg or 10.0) ** 2
        else:
            x[HEADING] = self.ekf.x[HEADING]
        x[BIAS_EAST:] = self.ekf.x[BIAS_EAST:]
        self.ekf.x = x
        self.ekf.P = np.diag(p)
        self.t = t
        self.counts["resets"] += 1

    # -- time --------------------------------------------------------------------------
    def predict_to(self, t: float) -> None:
        """Advances the state to time ``t`` (s); earlier times are ignored."""
        if self.t is None:
            self.t = t
            return
        dt = t - self.t
        if dt <= 0:
            return
        c = self.config
        x = self.ekf.x.copy()
        m = MOTION_DIM
        f = np.eye(DIM)
        f[:m, :m] = ctrv_jacobian(x[:m], dt)
        phi = math.exp(-dt / c.gps_bias_tau_s)
        f[BIAS_EAST, BIAS_EAST] = f[BIAS_NORTH, BIAS_NORTH] = phi
        q = np.zeros((DIM, DIM))
        q[:m, :m] = process_noise(x[:m], dt, c.accel_sigma_mps2, c.yaw_accel_sigma_radps2)
        q[BIAS_EAST, BIAS_EAST] = q[BIAS_NORTH, BIAS_NORTH] = c.gps_bias_sigma_m ** 2 * (1 - phi * phi)
        x[:m] = ctrv(x[:m], dt)
        x[BIAS_EAST:] *= phi
        self.ekf.x = x
        self.ekf.P = f @ self.ekf.P @ f.T + q
        self.t = t

    def _x_at(self, t: float) -> np.ndarray:
        """The state run back (by the motion model) to an earlier time ``t``; the state itself
        for the filter's time or later."""
        x = self.ekf.x
        if self.t is None or t >= self.t:
            return x
        lag = self.t - t
        back = x.copy()
        back[:MOTION_DIM] = ctrv(x[:MOTION_DIM], -lag)
        back[BIAS_EAST:] = x[BIAS_EAST:] / math.exp(-lag / self.config.gps_bias_tau_s)
        return back

    def _arrive(self, t: float, kind: str, count: bool = True) -> tuple[bool, bool]:
        """(usable, late) for a measurement stamped ``t``; a consistency test is not counted."""
        if self.t is not None and t < self.t:
            usable = self.t - t <= self.config.max_lag_s
            if count:
                self.counts[f"{kind}_late_{'applied' if usable else 'dropped'}"] += 1
            return usable, True
        self.predict_to(t)
        return True, False

    # -- the update with its gate ------------------------------------------------------
    def _update(self, kind: str, t: float, z: np.ndarray, h: np.ndarray, r: np.ndarray,
                angle_rows: tuple[int, ...] = (), apply: bool = True) -> UpdateResult:
        """Measurement ``z = h x + noise(r)`` of time ``t``: arrival (late or dropped), the
        prediction at ``t`` (the state run back for a late one), the gate, the update."""
        ok, late = self._arrive(t, kind, count=apply)
        if not ok:
            return UpdateResult(False, float("nan"), True, "too late")
        hx = h @ self._x_at(t)
        y = z - hx
        for i in angle_rows:
            y[i] = wrap_pi(y[i])
        lag = self.t - t if late else 0.0
        if lag > 0:                         # what the motion model cannot know over the lag
            q = process_noise(self.ekf.x[:MOTION_DIM], lag, self.config.accel_sigma_mps2,
                              self.config.yaw_accel_sigma_radps2)
            hm = h[:, :MOTION_DIM]
            r = r + hm @ q @ hm.T
        s = h @ self.ekf.P @ h.T + r
        nis = float(y @ np.linalg.solve(s, y))
        if not apply:                       # a consistency test only: no update, nothing counted
            return UpdateResult(nis <= self.gate[len(z)], nis, late, "test")
        if nis > self.gate[len(z)]:
            self.counts[f"{kind}_rejected"] += 1
            return UpdateResult(False, nis, late, "chi-square gate")

        def residual(a, b):
            d = np.asarray(a, float) - np.asarray(b, float)
            for i in angle_rows:
                d[i] = wrap_pi(d[i])
            return d

        self.ekf.dim_z = len(z)
        self.ekf.update(z, lambda x: h, lambda x: hx, R=r, residual=residual)
        self._forward()
        self.counts[f"{kind}_accepted"] += 1
        return UpdateResult(True, nis, late)

    def _forward(self) -> None:
        """The robot drives forwards: a negative speed estimate is projected onto speed 0 (the
        constraint's projection, covariance unchanged), never read as the opposite heading,
        which a compass would then contradict at every update."""
        x = self.ekf.x
        if x[SPEED] < 0:
            x[SPEED] = 0.0
            self.counts["speed_clamped"] += 1
        x[HEADING] = wrap_pi(x[HEADING])

    def update_position(self, t: float, east_m: float, north_m: float, sigma_m: float,
                        kind: str = "gps") -> UpdateResult:
        """A position fix (GPS, or vision without heading): sigma per axis, m."""
        h = np.zeros((2, DIM))
        h[0, EAST] = h[1, NORTH] = 1.0
        return self._update(kind, t, np.array([east_m, north_m]), h, np.eye(2) * sigma_m ** 2)

    def update_gps(self, t: float, east_m: float, north_m: float, sigma_m: float, apply: bool = True) -> UpdateResult:
        """A GPS fix: the receiver's stated sigma per axis (m) covers its bias and its white
        noise; the filter takes the bias as a state and ``gps_white_fraction`` of the sigma (at
        least ``gps_white_floor_m``) as the fix's own noise. (The consumer receivers simulated
        here: 3.6 m of wandering bias and 1.5 m of white noise per axis, 0.38 of 3.9 m.)
        ``apply=False``: the gate's verdict and the NIS only, the state untouched."""
        c = self.config
        white = max(c.gps_white_fraction * sigma_m, c.gps_white_floor_m)
        h = np.zeros((2, DIM))
        h[0, EAST] = h[1, NORTH] = 1.0
        h[0, BIAS_EAST] = h[1, BIAS_NORTH] = 1.0
        return self._update("gps", t, np.array([east_m, north_m]), h, np.eye(2) * white ** 2, apply=apply)

    @property
    def position_cov(self) -> np.ndarray:
        """The 2x2 east-north covariance (m^2)."""
        return self.ekf.P[:2, :2].copy()

    @property
    def speed_mps(self) -> float:
        return float(self.ekf.x[SPEED])

    def update_heading(self, t: float, heading_deg: float, sigma_deg: float, kind: str = "compass",
                       apply: bool = True) -> UpdateResult:
        """A true heading, degrees clockwise from north (``apply=False``: the gate's verdict only)."""
        h = np.zeros((1, DIM))
        h[0, HEADING] = 1.0
        return self._update(kind, t, np.array([math.radians(heading_deg)]), h,
                            np.array([[math.radians(sigma_deg) ** 2]]), (0,), apply)

    def update_velocity(self, t: float, speed_mps: float, course_deg: float, speed_sigma: float,
                        course_sigma_deg: float, kind: str = "gps_velocity") -> UpdateResult:
        """GPS speed over ground and course (true), as heading while moving (no side slip)."""
        h = np.zeros((2, DIM))
        h[0, SPEED] = 1.0
        h[1, HEADING] = 1.0
        r = np.diag([speed_sigma ** 2, math.radians(course_sigma_deg) ** 2])
        return self._update(kind, t, np.array([speed_mps, math.radians(course_deg)]), h, r, (1,))

    def update_speed(self, t: float, speed_mps: float, speed_sigma: float, kind: str = "gps_speed") -> UpdateResult:
        """GPS speed over ground alone: below walking pace its course is noise, but a robot that
        stopped must be seen to stop."""
        h = np.zeros((1, DIM))
        h[0, SPEED] = 1.0
        return self._update(kind, t, np.array([speed_mps]), h, np.array([[speed_sigma ** 2]]))

    def update_pose(self, t: float, east_m: float, north_m: float, heading_deg: float, sigma_m: float,
                    sigma_heading_deg: float, kind: str = "vision", apply: bool = True) -> UpdateResult:
        """A vision fix: position (sigma per axis, m) and true heading (sigma, deg)."""
        h = np.zeros((3, DIM))
        h[0, EAST] = h[1, NORTH] = h[2, HEADING] = 1.0
        r = np.diag([sigma_m ** 2, sigma_m ** 2, math.radians(sigma_heading_deg) ** 2])
        z = np.array([east_m, north_m, math.radians(heading_deg)])
        return self._update(kind, t, z, h, r, (2,), apply)

    # -- read out ----------------------------------------------------------------------
    @property
    def east_m(self) -> float:
        return float(self.ekf.x[EAST])

    @property
    def north_m(self) -> float:
        return float(self.ekf.x[NORTH])

    @property
    def heading_deg(self) -> float:
        return math.degrees(float(self.ekf.x[HEADING])) % 360.0

    @property
    def position_sigma_m(self) -> float:
        """sqrt of the mean of the two position variances (m)."""
        p = self.ekf.P
        return math.sqrt(max(0.5 * (p[EAST, EAST] + p[NORTH, NORTH]), 0.0))

    @property
    def heading_sigma_deg(self) -> float:
        return math.degrees(math.sqrt(max(self.ekf.P[HEADING, HEADING], 0.0)))
