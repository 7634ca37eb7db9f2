"""The visual odometry adapter: a frame pair's planar motion (:mod:`edge.odometry.visual`) to a
speed measurement (m/s, along the robot's forward axis) valid at the pair's midpoint.

The camera looks along the robot's forward axis, so the forward part of its displacement is
the robot's own whatever the lever arm (a turn moves the camera sideways, not forwards). Its
stated sigma is the fit's own times ``odometry.sigma_scale`` and ``odometry.sigma_floor_mps``
in quadrature: the fit sees its pixels' noise, not the platform's pitch wobble between the two
frames, which sets most of the error on simulated drives (0.07 m/s rms at 10 Hz, the fit's own
sigma 0.012 m/s: measured by ``tests/test_odometry.py``'s rendered drive and stated in
docs/loop.md).
"""

from __future__ import annotations

import math

from ..fusion.measurements import Measurement, Model
from ..odometry.visual import OdometryStep


class OdometryAdapter:
    def __init__(self, cfg):
        """``cfg``: the loop's :class:`~edge.loop.config.OdometryConfig`."""
        self.cfg = cfg

    def sigma_mps(self, step: OdometryStep) -> float:
        return math.hypot(self.cfg.sigma_scale * step.speed_sigma_mps, self.cfg.sigma_floor_mps) or 1e-3

    def measurement(self, step: OdometryStep, t_arrival: float) -> Measurement:
        """The step's mean speed, at the midpoint of its two frames."""
        sigma = self.sigma_mps(step)
        return Measurement("odometry", Model.SPEED, (step.speed_mps,), [[sigma ** 2]],
                           0.5 * (step.t0 + step.t1), t_arrival)
