"""The vision adapter: the fused method's estimate of a frame to a pose measurement (east,
north, true heading) with its own covariance, or the reason it is not one.

The estimate's sigmas are scaled by ``vision.sigma_scale`` (frames half a second apart see the
same scene, so their errors are correlated) and floored at ``vision.min_sigma_m``. An estimate
that no landmark confirmed (place recognition alone: along a street, views 10-20 m apart look
alike) is left out unless ``vision.use_unverified``; then with a sigma of at least
``unverified_sigma_floor_m`` and only while the filter is less certain than
``unverified_below_sigma_m``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..fusion.measurements import Measurement, Model
from ..lever_arm import LeverArm


@dataclass(frozen=True)
class VisionFix:
    """The measurement (None where refused, with ``reason``) and whether landmarks confirmed it."""

    measurement: Measurement | None
    verified: bool
    reason: str = ""


def is_verified(estimate) -> bool:
    """Whether the map's geometry fixed this estimate: mapped landmarks (its source names the
    geometric solve) or the map's 3D points (``structure``)."""
    return "geometric" in estimate.source or estimate.source in ("landmarks", "structure")


class VisionAdapter:
    def __init__(self, cfg, arm: LeverArm | None = None):
        """``cfg``: the loop's :class:`~edge.loop.config.VisionConfig`; ``arm``: where the camera
        sits (vision localizes the camera; the measurement is the robot's reference point)."""
        self.cfg = cfg
        self.arm = arm or LeverArm()

    def fix(self, estimate, t_frame: float, t_arrival: float, filter_sigma_m: float | None) -> VisionFix:
        v = self.cfg
        if estimate is None or estimate.sigma_m is None or estimate.sigma_heading_deg is None:
            return VisionFix(None, False, "no estimate")
        verified = is_verified(estimate)
        if estimate.sigma_m > v.max_sigma_m:
            return VisionFix(None, verified, "too uncertain")
        # a fix against a map model that states its placement: the placement is that model's
        # offset in the filter (shared by every fix against it), the rest is this fix's own
        model = estimate.map_model if v.map_offsets else None
        placement = float(estimate.map_sigma_m) if model is not None else 0.0
        own = math.sqrt(max(estimate.sigma_m ** 2 - placement ** 2, 0.0))
        sigma = max(own * v.sigma_scale, v.min_sigma_m)
        if not verified:
            if not v.use_unverified or (filter_sigma_m is not None and filter_sigma_m < v.unverified_below_sigma_m):
                return VisionFix(None, False, "unverified, not needed")
            sigma = max(sigma, v.unverified_sigma_floor_m)
        sigma_h = max(estimate.sigma_heading_deg * v.sigma_scale, 0.1)
        cov = np.diag([sigma ** 2, sigma ** 2, math.radians(sigma_h) ** 2])
        e, n = estimate.east_m, estimate.north_m
        if not self.arm.zero:
            e, n = self.arm.robot_from_camera(e, n, estimate.heading_deg)
            cov = self.arm.robot_covariance(cov, estimate.heading_deg)
        m = Measurement("vision", Model.POSE, (e, n, math.radians(estimate.heading_deg)), cov, t_frame, t_arrival,
                        map_model=model, map_sigma_m=placement)
        return VisionFix(m, verified)
