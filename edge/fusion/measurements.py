"""Typed measurements: what a sensor adapter hands the filter.

A :class:`Measurement` is frozen: its sensor, its model (which state entries it observes and
how), its value ``z`` and covariance ``r`` in the filter's units (ENU metres, radians clockwise
from true north, m/s), its time of validity and arrival on the loop's clock (seconds). The
adapters (:mod:`edge.adapters`) build them from raw input; the filter
(:class:`edge.fusion.ekf.FusionFilter`) applies them in time order.

Models (state x = east, north, heading, speed, yaw rate, GPS bias east, GPS bias north, compass
bias):

- ``GPS_POSITION``: z = (east, north) of the receiver = position + receiver bias + white noise;
- ``GPS_VELOCITY``: z = (speed over ground, course) = (speed, heading): no side slip;
- ``SPEED``: z = (speed,): the GPS below walking pace (the course is noise, the speed is not) and
  visual odometry (the camera's speed along its forward axis, :mod:`edge.odometry`);
- ``HEADING``: z = (true heading,) = heading + the compass's slowly wandering error: the compass
  through the declination (GPS course and vision observe the heading itself, so the compass's
  error is observable while either does);
- ``POSE``: z = (east, north, true heading): a vision fix with its own covariance. A fix against
  a map model that states its placement (``map_model``, ``map_sigma_m``) observes position + that
  model's offset (the survey bias its placement kept, shared by every fix against the model):
  the filter holds the offsets of the last :data:`MAP_SLOTS` models in the state's tail
  (:class:`edge.fusion.ekf.FusionFilter`), so fixes of one model are not counted as independent.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

EAST, NORTH, HEADING, SPEED, YAW_RATE, BIAS_EAST, BIAS_NORTH, COMPASS_BIAS = range(8)
MAP_SLOTS = 3                    # map models whose offset (east, north m) the state holds at once
MAP_OFFSET = 8                   # slot k's east offset is MAP_OFFSET + 2 k, its north the next
STATE_DIM = MAP_OFFSET + 2 * MAP_SLOTS


_PSI = HEADING      # the state indices under other names: inside the enum's body, ``HEADING`` and
_V = SPEED          # ``SPEED`` are members


class Model(enum.Enum):
    GPS_POSITION = ((EAST, BIAS_EAST), (NORTH, BIAS_NORTH))
    GPS_VELOCITY = ((_V,), (_PSI,))
    SPEED = ((_V,),)
    HEADING = ((_PSI, COMPASS_BIAS),)
    POSE = ((EAST,), (NORTH,), (_PSI,))

    @property
    def dim(self) -> int:
        return len(self.value)

    @property
    def h(self) -> np.ndarray:
        """The (dim, STATE_DIM) measurement matrix: each row sums the state entries it names (no map
        offset: the filter adds the columns of a fix's slot)."""
        h = np.zeros((self.dim, STATE_DIM))
        for row, entries in enumerate(self.value):
            for k in entries:
                h[row, k] = 1.0
        return h

    @property
    def angle_rows(self) -> tuple[int, ...]:
        """Rows whose residual is an angle (wrapped to [-pi, pi))."""
        return tuple(i for i, entries in enumerate(self.value) if HEADING in entries)


@dataclass(frozen=True)
class Measurement:
    """One measurement for the filter. ``z`` and ``r`` are read-only copies; ``r`` is checked
    symmetric positive definite. ``t_valid``: the instant the value describes (s, loop clock);
    ``t_arrival``: when the loop received it (same clock)."""

    sensor: str                  # gps, gps_velocity, gps_speed, compass, vision, odometry: the gate's name
    model: Model
    z: np.ndarray
    r: np.ndarray
    t_valid: float
    t_arrival: float
    clock: str = "loop"          # the clock both times are on: monotonic on the robot, session in replay
    map_model: int | None = None  # a POSE against this map model: z = position + the model's offset
    map_sigma_m: float = 0.0      # that offset's prior one-sigma per axis (m): the model's placement

    def __post_init__(self):
        z = np.array(self.z, dtype=float).reshape(-1)
        r = np.array(self.r, dtype=float).reshape(len(z), len(z)) if np.ndim(self.r) else \
            np.array([[float(self.r)]])
        if len(z) != self.model.dim:
            raise ValueError(f"{self.sensor}: {self.model.name} takes {self.model.dim} values, not {len(z)}")
        if not (np.all(np.isfinite(z)) and np.all(np.isfinite(r))):
            raise ValueError(f"{self.sensor}: a measurement with a non-finite value or covariance")
        if np.abs(r - r.T).max() > 1e-9 * max(1.0, float(np.abs(r).max())) or np.linalg.eigvalsh(r).min() <= 0.0:
            raise ValueError(f"{self.sensor}: the covariance is not symmetric positive definite")
        if self.map_model is not None and (self.model is not Model.POSE or not self.map_sigma_m > 0.0
                                           or not math.isfinite(self.map_sigma_m)):
            raise ValueError(f"{self.sensor}: a map model's offset needs a POSE and a positive map_sigma_m")
        z.setflags(write=False)
        r.setflags(write=False)
        object.__setattr__(self, "z", z)
        object.__setattr__(self, "r", r)

    @property
    def dof(self) -> int:
        return self.model.dim
