"""The fusion filter: an extended Kalman filter over :mod:`.motion`'s CTRV state plus the GPS
receiver's wandering bias and the compass's, which owns time.

State x = [east m, north m, heading rad (clockwise from true north), speed m/s, yaw rate
rad/s (clockwise), GPS bias east m, GPS bias north m, compass bias rad, then the map offsets:
east m, north m of each of :data:`~.measurements.MAP_SLOTS` map models], ENU of the map's datum.

- The GPS bias is a first-order Gauss-Markov process (``gps_bias_sigma_m``, ``gps_bias_tau_s``):
  a consumer receiver's error is mostly a slowly wandering bias, not white noise, and with
  vision in the filter the bias is observable, so a jump shows as a jump of the innovation.
- The compass bias (``compass_bias_sigma_deg``, ``compass_bias_tau_s``, also Gauss-Markov) is
  the compass's slowly wandering error: what a calibration at rest leaves, a motor field at a
  steady speed, hard iron that drifts. The compass measures heading + bias; GPS course and
  vision measure the heading itself, so while either does the bias is learnt, and a biased
  compass neither turns the dead-reckoned track aside nor drags the position through the GPS
  bias. In an outage the bias learnt before it is kept (a long ``compass_bias_tau_s``).
- The map offsets: a map is reconstructed as separate models, each placed on its survey's GPS,
  so each keeps a shift of its own (its placement sigma, which the map states) that every fix
  against it shares. Counted as white noise, a hundred fixes of one model would make the filter
  sure of a position that is off by that shift, and slow to take the next model's word (issue
  13). A fix that names its model observes position + the model's offset; the offsets of the
  last :data:`~.measurements.MAP_SLOTS` models live in the state (a slot taken by a new model
  starts at 0 with the model's placement variance, uncorrelated; the least recently used model
  gives its slot up; a fix the gate refuses takes none), each a slow random walk
  (``map_offset_walk_m``: a model's rotation and scale errors shift it along its length). A
  position reset forgets them: they were learnt against the place the filter has just lost.

filterpy is used as designed: :class:`CtrvEKF` is filterpy's ``ExtendedKalmanFilter`` with
``predict_x`` overridden, as filterpy's documentation says to do for a nonlinear transition;
its ``predict()`` then propagates P with ``F`` (the transition's Jacobian) and ``Q``, and its
``update()`` takes each measurement's H, R and a residual that wraps angles.

Time: the filter keeps a history of its state after every measurement over ``history_s``
seconds. A measurement whose time of validity lies before the newest one (every GPS epoch
arrives ~0.8 s late, every vision result tens of milliseconds late) reverts the filter to the
state just before that time, is applied there, and the later measurements are applied again
in order (robot_localization's ``smooth_lagged_data``): exactly what applying them all in time
order would have given. Later than the horizon, it is dropped and counted. Resets (a new
initial fix, a heading reset) are operations of the filter, kept in the same history.

Gates: every measurement passes a chi-square gate on its normalised innovation squared (NIS)
first, at its sensor's probability (``gate_<sensor>``), the quantile computed for its degrees
of freedom (:func:`.chi2.chi2_quantile`).
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from .chi2 import chi2_quantile
from .measurements import (BIAS_EAST, BIAS_NORTH, COMPASS_BIAS, EAST, HEADING, MAP_OFFSET, MAP_SLOTS, NORTH, SPEED,
                           STATE_DIM, YAW_RATE, Measurement)
from .motion import DIM as MOTION_DIM
from .motion import ctrv, ctrv_jacobian, process_noise, wrap_pi

DIM = STATE_DIM
SENSORS = ("gps", "gps_velocity", "gps_speed", "compass", "vision", "odometry")


@dataclass
class FilterConfig:
    accel_sigma_mps2: float = 1.0         # white longitudinal acceleration (0.3 was tried: better through
                                          # outages, worse in clear sky; docs/loop.md)
    yaw_accel_sigma_radps2: float = 1.0   # white yaw acceleration (a wheelchair turns 35 deg/s in 0.5 s)
    history_s: float = 2.0                # late measurements within this are applied exactly; later: dropped
    initial_sigma_m: float = 50.0
    initial_heading_sigma_deg: float = 180.0
    gps_bias_sigma_m: float = 3.5         # per axis, the receiver's wandering error (one sigma)
    gps_bias_tau_s: float = 60.0          # its correlation time
    compass_bias_sigma_deg: float = 3.0   # the compass's wandering error (one sigma)
    compass_bias_tau_s: float = 600.0     # its correlation time
    map_offset_walk_m: float = 0.05       # a map model's offset's random walk (m per sqrt s, per axis)
    gate_gps: float = 0.99                # each sensor's chi-square gate probability on its NIS
    gate_gps_velocity: float = 0.99
    gate_gps_speed: float = 0.99
    gate_compass: float = 0.99
    gate_vision: float = 0.99
    gate_odometry: float = 0.99

    def gate(self, sensor: str, dof: int) -> float:
        return chi2_quantile(getattr(self, f"gate_{sensor}"), dof)


@dataclass
class UpdateResult:
    accepted: bool
    nis: float
    late: bool = False
    reason: str = ""
    map_offset_started: bool = False   # the fix's map model took a slot afresh


@dataclass(frozen=True)
class FilterState:
    """The filter's estimate at ``t`` (s): state ``x`` and covariance ``p`` (read-only)."""

    t: float
    x: np.ndarray
    p: np.ndarray

    @property
    def east_m(self) -> float:
        return float(self.x[EAST])

    @property
    def north_m(self) -> float:
        return float(self.x[NORTH])

    @property
    def heading_deg(self) -> float:
        """True heading, degrees clockwise from north, in [0, 360)."""
        return math.degrees(float(self.x[HEADING])) % 360.0

    @property
    def speed_mps(self) -> float:
        return float(self.x[SPEED])

    @property
    def yaw_rate_dps(self) -> float:
        """Degrees per second, clockwise positive (as the heading)."""
        return math.degrees(float(self.x[YAW_RATE]))

    @property
    def position_cov(self) -> np.ndarray:
        """The 2x2 east-north covariance (m^2)."""
        return np.array(self.p[:2, :2])

    @property
    def position_sigma_m(self) -> float:
        """sqrt of the mean of the two position variances (m)."""
        return math.sqrt(max(0.5 * (self.p[EAST, EAST] + self.p[NORTH, NORTH]), 0.0))

    @property
    def heading_sigma_deg(self) -> float:
        return math.degrees(math.sqrt(max(self.p[HEADING, HEADING], 0.0)))

    @property
    def compass_bias_deg(self) -> float:
        """The compass's error as the filter has it (deg): compass = true heading + this."""
        return math.degrees(float(self.x[COMPASS_BIAS]))

    @property
    def compass_bias_sigma_deg(self) -> float:
        return math.degrees(math.sqrt(max(self.p[COMPASS_BIAS, COMPASS_BIAS], 0.0)))


def transition(x: np.ndarray, dt: float, c: FilterConfig) -> np.ndarray:
    """The state after ``dt`` s: CTRV for the motion, exp(-dt/tau) for each bias."""
    out = np.array(x, dtype=float)
    out[:MOTION_DIM] = ctrv(x[:MOTION_DIM], dt)
    out[BIAS_EAST:BIAS_NORTH + 1] *= math.exp(-dt / c.gps_bias_tau_s)
    out[COMPASS_BIAS] *= math.exp(-dt / c.compass_bias_tau_s)
    return out


def transition_jacobian_and_noise(x: np.ndarray, dt: float, c: FilterConfig,
                                  gps_scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """(F, Q) of :func:`transition` at ``x`` over ``dt`` s; ``gps_scale`` multiplies the GPS bias's
    variance (a receiver learned to be noisier than its preset: see :attr:`FusionFilter.gps_scale`)."""
    m = MOTION_DIM
    f = np.eye(DIM)
    f[:m, :m] = ctrv_jacobian(x[:m], dt)
    phi = math.exp(-dt / c.gps_bias_tau_s)
    f[BIAS_EAST, BIAS_EAST] = f[BIAS_NORTH, BIAS_NORTH] = phi
    q = np.zeros((DIM, DIM))
    q[:m, :m] = process_noise(x[:m], dt, c.accel_sigma_mps2, c.yaw_accel_sigma_radps2)
    q[BIAS_EAST, BIAS_EAST] = q[BIAS_NORTH, BIAS_NORTH] = gps_scale * c.gps_bias_sigma_m ** 2 * (1 - phi * phi)
    phi = math.exp(-dt / c.compass_bias_tau_s)
    f[COMPASS_BIAS, COMPASS_BIAS] = phi
    q[COMPASS_BIAS, COMPASS_BIAS] = math.radians(c.compass_bias_sigma_deg) ** 2 * (1 - phi * phi)
    i = np.arange(MAP_OFFSET, DIM)
    q[i, i] = c.map_offset_walk_m ** 2 * dt
    return f, q


class CtrvEKF(ExtendedKalmanFilter):
    """filterpy's EKF with the nonlinear transition: ``predict_x`` overridden (filterpy's
    documented way), ``F`` and ``Q`` set for each step by :meth:`advance`."""

    def __init__(self, config: FilterConfig):
        super().__init__(dim_x=DIM, dim_z=1)
        self.config = config
        self.dt = 0.0
        self.gps_scale = 1.0

    def predict_x(self, u=0):
        self.x = transition(self.x, self.dt, self.config)

    def advance(self, dt: float) -> None:
        if dt <= 0.0:
            return
        self.F, self.Q = transition_jacobian_and_noise(self.x, dt, self.config, self.gps_scale)
        self.dt = dt
        self.predict()


def _residual_fn(angle_rows: tuple[int, ...]):
    def residual(a, b):
        d = np.asarray(a, float) - np.asarray(b, float)
        for i in angle_rows:
            d[i] = wrap_pi(d[i])
        return d
    return residual


@dataclass(frozen=True)
class Reset:
    """A filter operation at ``t``: a new position fix (``position`` = (east, north, sigma), speed
    and yaw rate back to rest unless ``keep_motion``) and/or a heading (``heading`` = (deg, sigma deg)) whose
    correlations with the rest of the state are cleared. ``from_compass``: the heading is a
    compass reading, so the heading set is the reading less the filter's compass bias, its
    variance the reading's plus the bias's, and it is correlated with the bias as that implies
    (the exact update of a heading known only through the compass)."""

    t: float
    position: tuple[float, float, float] | None = None
    heading: tuple[float, float] | None = None
    reason: str = ""
    keep_motion: bool = False     # a position reset keeps the speed and yaw rate (and their variances)
    from_compass: bool = False


_NO_SLOTS = (None,) * MAP_SLOTS


@dataclass
class _Entry:
    t: float
    x: np.ndarray
    p: np.ndarray
    item: Measurement | Reset
    accepted: bool = True
    slots: tuple = _NO_SLOTS     # the map-offset slots after it (see :meth:`FusionFilter._take_slot`)


def _slot_index(slot: int) -> tuple[int, int]:
    """The state indices (east, north) of map-offset slot ``slot``."""
    return MAP_OFFSET + 2 * slot, MAP_OFFSET + 2 * slot + 1


@dataclass
class FusionFilter:
    """The filter and its history. Nothing outside writes its state: measurements go through
    :meth:`update`, consistency checks through :meth:`test`, resets through :meth:`initialise`
    and :meth:`reset_heading`; :meth:`state_at` reads a prediction without changing anything."""

    config: FilterConfig = field(default_factory=FilterConfig)

    def __post_init__(self):
        self.kf = CtrvEKF(self.config)
        c = self.config
        self._initial_p = np.diag([c.initial_sigma_m ** 2, c.initial_sigma_m ** 2,
                                   math.radians(c.initial_heading_sigma_deg) ** 2, 4.0, 0.01,
                                   c.gps_bias_sigma_m ** 2, c.gps_bias_sigma_m ** 2,
                                   math.radians(c.compass_bias_sigma_deg) ** 2] + [0.0] * (2 * MAP_SLOTS))
        self.kf.x = np.zeros(DIM)
        self.kf.P = self._initial_p.copy()
        self.history: list[_Entry] = []
        self.counts: Counter = Counter()
        self._slots: tuple = _NO_SLOTS       # per slot: (map model, time last used), or None

    @property
    def gps_scale(self) -> float:
        """How much larger than the configuration says the GPS model's variances are taken (1: as
        configured): the bias process's here, each fix's white noise by whoever builds the fix
        (:class:`~edge.loop.loop.Loop`, from :attr:`~.gps_health.GpsHealth.nis_scale`)."""
        return self.kf.gps_scale

    @gps_scale.setter
    def gps_scale(self, value: float) -> None:
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"gps_scale must be a positive number, not {value!r}")
        self.kf.gps_scale = float(value)

    # -- time ---------------------------------------------------------------------------
    @property
    def initialised(self) -> bool:
        return bool(self.history)

    @property
    def t(self) -> float | None:
        """The time of the newest measurement or reset (s); None before the first fix."""
        return self.history[-1].t if self.history else None

    def state_at(self, t: float) -> FilterState:
        """The estimate predicted to ``t`` (no earlier than the newest measurement), the filter
        unchanged."""
        if not self.history:
            raise RuntimeError("the filter has no fix yet")
        x, p = self.kf.x.copy(), self.kf.P.copy()
        self.kf.advance(t - self.history[-1].t)
        out = FilterState(max(t, self.history[-1].t), self.kf.x.copy(), self.kf.P.copy())
        self.kf.x, self.kf.P = x, p
        out.x.setflags(write=False)
        out.p.setflags(write=False)
        return out

    def _base(self, t: float) -> int:
        """How many entries lie at or before ``t`` (at least the first): the newest of them is the
        state a measurement of time ``t`` starts from."""
        i = len(self.history)
        while i > 1 and self.history[i - 1].t > t:
            i -= 1
        return i

    def _rewind(self, t: float) -> list[_Entry]:
        """Back to the state of the newest entry at or before ``t``; the entries after it, oldest first."""
        i = self._base(t)
        later = self.history[i:]
        del self.history[i:]
        base = self.history[-1]
        self.kf.x, self.kf.P = base.x.copy(), base.p.copy()
        self._slots = base.slots
        return later

    def _replay(self, later: list[_Entry]) -> None:
        for entry in later:
            self.counts["replayed"] += 1
            if isinstance(entry.item, Reset):
                self._apply_reset(entry.item)
            elif self._apply(entry.item).accepted != entry.accepted:
                self.counts["replay_verdict_changed"] += 1

    def _prune(self) -> None:
        horizon = self.history[-1].t - self.config.history_s
        while len(self.history) > 1 and self.history[1].t <= horizon:
            self.history.pop(0)

    def _late(self, t: float) -> str | None:
        """None where a measurement of time ``t`` can be applied (now or by replay), else why not."""
        if not self.history:
            return "not initialised"
        if t >= self.history[-1].t:
            return None
        if self.history[-1].t - t > self.config.history_s or t < self.history[0].t:
            return "too late"
        return None

    # -- measurements ---------------------------------------------------------------------
    def map_models(self) -> dict[int, tuple[float, float, float]]:
        """The map models whose offset the filter holds now: model -> (east m, north m, sigma m
        per axis)."""
        out = {}
        for k, slot in enumerate(self._slots):
            if slot is not None:
                ie, i_n = _slot_index(k)
                out[slot[0]] = (float(self.kf.x[ie]), float(self.kf.x[i_n]),
                                math.sqrt(max(0.5 * (self.kf.P[ie, ie] + self.kf.P[i_n, i_n]), 0.0)))
        return out

    def _take_slot(self, m: Measurement) -> tuple[int, bool]:
        """Give ``m``'s map model a slot (the filter at ``m.t_valid``): its own if it holds one,
        else a free one or the least recently used one, restarted at offset 0 with the model's
        placement variance and no correlation. (The slot, whether it was restarted.)"""
        slots = list(self._slots)
        held = [k for k, s in enumerate(slots) if s is not None and s[0] == m.map_model]
        if held:
            k = held[0]
        else:
            free = [k for k, s in enumerate(slots) if s is None]
            k = free[0] if free else min(range(len(slots)), key=lambda j: slots[j][1])
            x, p = self.kf.x, self.kf.P
            for i in _slot_index(k):
                x[i] = 0.0
                p[i, :] = 0.0
                p[:, i] = 0.0
                p[i, i] = m.map_sigma_m ** 2
        slots[k] = (m.map_model, m.t_valid)
        self._slots = tuple(slots)
        return k, not held

    def _innovation(self, m: Measurement, slot: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                                             np.ndarray]:
        """(H, residual y, S, H x) of ``m`` against the filter's state at ``m.t_valid``
        (the filter already there; a map model's fix: ``slot``, the one it took)."""
        h = m.model.h
        if slot is not None:
            ie, i_n = _slot_index(slot)
            h[0, ie] = h[1, i_n] = 1.0
        hx = h @ self.kf.x
        y = m.z - hx
        for i in m.model.angle_rows:
            y[i] = wrap_pi(y[i])
        s = h @ self.kf.P @ h.T + m.r
        return h, y, s, hx

    def _apply(self, m: Measurement) -> UpdateResult:
        """Predict to the measurement's time, gate, update; recorded in the history."""
        self.kf.advance(m.t_valid - self.history[-1].t)
        slot, started, before = None, False, None
        if m.map_model is not None:
            before = (self.kf.x.copy(), self.kf.P.copy(), self._slots)
            slot, started = self._take_slot(m)
        h, y, s, hx = self._innovation(m, slot)
        nis = float(y @ np.linalg.solve(s, y))
        accepted = nis <= self.config.gate(m.sensor, m.dof)
        if accepted:
            self.kf.update(m.z, lambda x: h, lambda x: hx, R=m.r, residual=_residual_fn(m.model.angle_rows))
            self._forward()
        elif before is not None:                 # a refused fix takes no model's slot from it
            self.kf.x, self.kf.P, self._slots = before
        self.history.append(_Entry(max(m.t_valid, self.history[-1].t), self.kf.x.copy(), self.kf.P.copy(), m,
                                   accepted, self._slots))
        return UpdateResult(accepted, nis, reason="" if accepted else "chi-square gate",
                            map_offset_started=accepted and started)

    def update(self, m: Measurement) -> UpdateResult:
        """Apply ``m`` at its time of validity: gated; a late one by revert and replay."""
        why = self._late(m.t_valid)
        if why is not None:
            self.counts[f"{m.sensor}_{why.replace(' ', '_')}"] += 1
            return UpdateResult(False, float("nan"), why == "too late", why)
        late = m.t_valid < self.history[-1].t
        later = self._rewind(m.t_valid) if late else []
        result = self._apply(m)
        self._replay(later)
        self._prune()
        result.late = late
        self.counts[f"{m.sensor}_{'accepted' if result.accepted else 'rejected'}"] += 1
        if result.map_offset_started:            # counted here, once: not again as later measurements replay
            self.counts["map_offset_starts"] += 1
        if late:
            self.counts[f"{m.sensor}_late_applied"] += 1
        return result

    def test(self, m: Measurement) -> UpdateResult:
        """The gate's verdict and the NIS of ``m`` against the state at its time; nothing changes."""
        why = self._late(m.t_valid)
        if why is not None:
            return UpdateResult(False, float("nan"), why == "too late", why)
        x, p, slots = self.kf.x.copy(), self.kf.P.copy(), self._slots
        i = self._base(m.t_valid)
        base = self.history[i - 1]
        self.kf.x, self.kf.P, self._slots = base.x.copy(), base.p.copy(), base.slots
        self.kf.advance(m.t_valid - base.t)
        slot = self._take_slot(m)[0] if m.map_model is not None else None
        _, y, s, _ = self._innovation(m, slot)
        self.kf.x, self.kf.P, self._slots = x, p, slots
        nis = float(y @ np.linalg.solve(s, y))
        return UpdateResult(nis <= self.config.gate(m.sensor, m.dof), nis, i < len(self.history), "test")

    def _forward(self) -> None:
        """The robot drives forwards: a negative speed estimate is projected onto speed 0 (the
        constraint's projection, covariance unchanged), never read as the opposite heading."""
        x = self.kf.x
        if x[SPEED] < 0:
            x[SPEED] = 0.0
            self.counts["speed_clamped"] += 1
        x[HEADING] = wrap_pi(x[HEADING])

    # -- resets: operations of the filter ------------------------------------------------
    def _apply_reset(self, r: Reset) -> None:
        if self.history:
            self.kf.advance(r.t - self.history[-1].t)
        x, p = self.kf.x.copy(), self.kf.P.copy()
        if r.position is not None:
            e, n, sigma = r.position
            d = np.diag(p).copy()
            d[EAST] = d[NORTH] = sigma ** 2
            x[EAST], x[NORTH] = e, n
            if not r.keep_motion:
                d[SPEED], d[YAW_RATE] = 4.0, 0.01
                x[SPEED], x[YAW_RATE] = 0.0, 0.0
            p = np.diag(d)
            i = np.arange(MAP_OFFSET, DIM)          # a new place: the map offsets learnt against the old
            x[i] = 0.0                               # one are forgotten (the next fix of a model takes
            p[i, i] = 0.0                            # its slot afresh)
            self._slots = _NO_SLOTS
        if r.heading is not None:
            heading, sigma = r.heading
            p[HEADING, :] = 0.0
            p[:, HEADING] = 0.0
            if r.from_compass:           # heading = reading - bias
                x[HEADING] = wrap_pi(math.radians(heading) - x[COMPASS_BIAS])
                p[HEADING, :] = p[:, HEADING] = -p[COMPASS_BIAS, :]
                p[HEADING, HEADING] = math.radians(sigma) ** 2 + p[COMPASS_BIAS, COMPASS_BIAS]
            else:
                x[HEADING] = wrap_pi(math.radians(heading))
                p[HEADING, HEADING] = math.radians(sigma) ** 2
        self.kf.x, self.kf.P = x, p
        t = r.t if not self.history else max(r.t, self.history[-1].t)
        self.history.append(_Entry(t, x.copy(), p.copy(), r, slots=self._slots))

    def _reset(self, r: Reset) -> bool:
        if self._late(r.t) == "too late":
            self.counts["reset_too_late"] += 1
            return False
        later = self._rewind(r.t) if self.history and r.t < self.history[-1].t else []
        self._apply_reset(r)
        self._replay(later)
        self._prune()
        self.counts["resets"] += 1
        if r.position is not None:
            self.counts["position_resets"] += 1      # the filter was placed (the first time included)
        return True

    def initialise(self, t: float, east_m: float, north_m: float, sigma_m: float,
                   heading_deg: float | None = None, heading_sigma_deg: float | None = None,
                   reason: str = "first fix", keep_motion: bool = False, from_compass: bool = False) -> bool:
        """Place the filter at a fix of time ``t``: position with its sigma per axis (m), speed and
        yaw rate at rest (``keep_motion``: as they were: the filter lost its place, not its
        motion), optionally a true heading (deg, sigma deg; ``from_compass``: a compass reading,
        see :class:`Reset`); the biases are kept."""
        heading = None if heading_deg is None else (heading_deg, heading_sigma_deg or 10.0)
        if not self.history:
            self.kf.x = np.zeros(DIM)
            self.kf.P = self._initial_p.copy()
        return self._reset(Reset(t, (east_m, north_m, sigma_m), heading, reason, keep_motion and bool(self.history),
                                 from_compass and heading is not None))

    def reset_heading(self, t: float, heading_deg: float, sigma_deg: float, reason: str = "",
                      from_compass: bool = False) -> bool:
        """Set the heading at ``t`` (true, degrees) with its sigma, its correlations cleared
        (``from_compass``: a compass reading, see :class:`Reset`)."""
        return self._reset(Reset(t, None, (heading_deg, sigma_deg), reason, from_compass=from_compass))
