"""What the drivers hand the loop: typed, timestamped events (seconds on the loop's clock: the
monotonic clock on the robot, the session's in replay)."""

from __future__ import annotations

from dataclasses import dataclass

from firmware_bridge.nmea.fix import GpsFix

from ..adapters.compass import CompassSample


@dataclass(frozen=True)
class GgaEvent:
    """A GGA sentence the moment it arrived (``gps.early_gga``)."""

    t: float
    gga: object                      # firmware_bridge.nmea.sentences.GGA


@dataclass(frozen=True)
class GpsEpochEvent:
    """A receiver epoch, complete at ``t``."""

    t: float
    fix: GpsFix


@dataclass(frozen=True)
class CompassEvent:
    """One calibrated compass reading."""

    sample: CompassSample

    @property
    def t(self) -> float:
        return self.sample.t


@dataclass(frozen=True)
class AccelEvent:
    """One accelerometer sample: specific force (m/s^2) in the robot's axes (x forward, y left,
    z up; at rest on level ground (0, 0, +9.81)), read at ``t``."""

    t: float
    mps2: tuple[float, float, float]


@dataclass(frozen=True)
class VisionEvent:
    """A vision result (:class:`~edge.loop.vision.VisionResult`) delivered at ``t``; its
    estimates describe the frame taken at ``result.t_frame``."""

    t: float
    result: object


@dataclass(frozen=True)
class OdometryEvent:
    """Visual odometry between two frames (:class:`~edge.odometry.visual.OdometryStep`),
    delivered at ``t``."""

    t: float
    step: object


@dataclass(frozen=True)
class FrameEvent:
    """A camera frame (JPEG bytes or a BGR image) taken at ``t``: for the driver's vision
    scheduling, not for the loop."""

    t: float
    frame: object
