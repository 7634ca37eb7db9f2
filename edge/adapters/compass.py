"""The compass adapter: calibrated magnetic headings (and the field's magnitude) at the chip's
rate to true-heading measurements at ``compass.update_hz``: the readings since the last one
averaged on the circle, the declination added (:func:`edge.angles.true_from_magnetic_deg`)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..angles import circular_mean_deg, true_from_magnetic_deg
from ..fusion.measurements import Measurement, Model


@dataclass(frozen=True)
class CompassSample:
    """One calibrated reading: magnetic heading (degrees clockwise from magnetic north) and the
    field's magnitude (uT), at ``t`` (s, loop clock); ``field_robot`` the calibrated field
    (gauss, robot axes) for tilt compensation, ``tilt_compensated`` whether the heading was."""

    t: float
    magnetic_deg: float
    field_ut: float | None = None
    field_robot: tuple[float, float, float] | None = None
    tilt_compensated: bool = False


class CompassAdapter:
    def __init__(self, cfg, compensated_sigma_deg: float | None = None):
        """``cfg``: the loop's :class:`~edge.loop.config.CompassConfig`; ``compensated_sigma_deg``:
        one sigma of a tilt-compensated heading (deg; None: no accelerometer)."""
        self.cfg = cfg
        self.compensated_sigma_deg = compensated_sigma_deg
        self._buf: list[float] = []
        self._compensated = True
        self._next: float | None = None

    def true_deg(self, magnetic_deg: float) -> float:
        return float(true_from_magnetic_deg(magnetic_deg, self.cfg.declination_deg))

    def add(self, sample: CompassSample) -> Measurement | None:
        """The averaged true heading when one is due (the first sample at once), else None."""
        self._buf.append(sample.magnetic_deg)
        self._compensated &= sample.tilt_compensated
        if self._next is None:
            self._next = sample.t
        if sample.t < self._next:
            return None
        self._next = sample.t + 1.0 / self.cfg.update_hz
        heading = self.true_deg(circular_mean_deg(np.array(self._buf)))
        sigma = self.compensated_sigma_deg if self._compensated and self.compensated_sigma_deg is not None \
            else self.cfg.heading_sigma_deg       # every reading averaged was tilt-compensated, or the budget
        self._buf.clear()
        self._compensated = True
        return Measurement("compass", Model.HEADING, (math.radians(heading),),
                           [[math.radians(sigma) ** 2]], sample.t, sample.t)
