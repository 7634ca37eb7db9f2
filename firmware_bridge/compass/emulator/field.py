"""What an emulated magnetometer measures: the field in the chip's axes over time.

``RecordedField`` replays a real recording (zero-order hold between samples);
``EarthFieldModel`` synthesises the earth's field seen by a sensor on a robot turning
through a heading profile, with hard- and soft-iron distortion and noise. Both return
gauss in the chip's own x, y, z axes.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..recording import CountsRecording


class RecordedField:
    def __init__(self, recording: CountsRecording):
        self.recording = recording
        self._gauss = recording.gauss
        self.t_start = float(recording.t_s[0])
        self.t_end = float(recording.t_s[-1])

    def field_at(self, t: float) -> np.ndarray:
        i = int(np.searchsorted(self.recording.t_s, t, side="right")) - 1
        return self._gauss[max(i, 0)]


class EarthFieldModel:
    """The earth's field on a level robot, as a chip mounted on it measures it.

    Robot frame: x forward, y left, z up. ``heading_deg(t)`` is the robot's magnetic
    heading (degrees clockwise from magnetic north). ``mounting`` is the 3x3 rotation
    taking chip axes to robot axes (its columns are the chip's axes in the robot
    frame). Distortion: measured = soft_iron @ true + hard_iron_ga + noise.
    Defaults: about 46 uT with 49 degrees inclination, as near Tokyo.
    """

    def __init__(
        self,
        heading_deg: Callable[[float], float],
        total_ga: float = 0.46,
        inclination_deg: float = 49.0,
        mounting: np.ndarray | None = None,
        hard_iron_ga=(0.0, 0.0, 0.0),
        soft_iron: np.ndarray | None = None,
        noise_ga: float = 0.0,
        seed: int = 0,
        t_start: float = 0.0,
        t_end: float = float("inf"),
    ):
        self.heading_deg = heading_deg
        self.total_ga = total_ga
        self.inclination_deg = inclination_deg
        self.mounting = np.eye(3) if mounting is None else np.asarray(mounting, float)
        self.hard_iron = np.asarray(hard_iron_ga, float)
        self.soft_iron = np.eye(3) if soft_iron is None else np.asarray(soft_iron, float)
        self.noise_ga = noise_ga
        self._rng = np.random.default_rng(seed)
        self.t_start, self.t_end = t_start, t_end

    def true_field_robot(self, t: float) -> np.ndarray:
        psi = np.radians(self.heading_deg(t))
        inc = np.radians(self.inclination_deg)
        horizontal = self.total_ga * np.cos(inc)
        # Magnetic north seen from a robot at heading psi lies at (cos psi, sin psi)
        # in its forward-left plane; the vertical component points down.
        return np.array(
            [horizontal * np.cos(psi), horizontal * np.sin(psi), -self.total_ga * np.sin(inc)]
        )

    def field_at(self, t: float) -> np.ndarray:
        chip = self.mounting.T @ self.true_field_robot(t)
        measured = self.soft_iron @ chip + self.hard_iron
        if self.noise_ga:
            measured = measured + self._rng.normal(0.0, self.noise_ga, 3)
        return measured
