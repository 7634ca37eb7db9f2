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
    field's magnitude (uT), at ``t`` (s, loop clock)."""

    t: float
    magnetic_deg: float
    field_ut: float | None = None


class CompassAdapter:
    def __init__(self, cfg):
        """``cfg``: the loop's :class:`~edge.loop.config.CompassConfig`."""
        self.cfg = cfg
        self._buf: list[float] = []
        self._next: float | None = None

    def true_deg(self, magnetic_deg: float) -> float:
        return float(true_from_magnetic_deg(magnetic_deg, self.cfg.declination_deg))

    def add(self, sample: CompassSample) -> Measurement | None:
        """The averaged true heading when one is due (the first sample at once), else None."""
        self._buf.append(sample.magnetic_deg)
        if self._next is None:
            self._next = sample.t
        if sample.t < self._next:
            return None
        self._next = sample.t + 1.0 / self.cfg.update_hz
        heading = self.true_deg(circular_mean_deg(np.array(self._buf)))
        self._buf.clear()
        return Measurement("compass", Model.HEADING, (math.radians(heading),),
                           [[math.radians(self.cfg.heading_sigma_deg) ** 2]], sample.t, sample.t)
