"""Frame-to-frame visual odometry on the ground plane: corners on the ground in one frame,
tracked into the next (pyramidal Lucas-Kanade, checked backwards), the tracks that one plane's
homography explains (RANSAC: pedestrians, cars and facades left out), tracked again against the
next frame warped onto the first by that homography (the ground's patches then keep their shape),
then the camera's planar motion from them (:mod:`.ground_plane`), metric through the camera's
height.

Pixel coordinates are continuous (the top-left pixel's centre at 0.5, 0.5), as the intrinsics'
principal point is; the frames are the pipeline's (:func:`edge.frames.to_320x240`).
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass

import cv2
import numpy as np

from ..intrinsics import CameraIntrinsics
from .ground_plane import PlanarMotion, back_project, ground_normal, solve_planar_motion

LK_WINDOW = (15, 15)
LK_LEVELS = 3
BACK_CHECK_PX = 0.5         # a track whose backward track misses its start by more: dropped
HOMOGRAPHY_PX = 1.5         # RANSAC threshold of the ground's homography (first tracks)
REFINED_PX = 1.0            # ... and of the refined tracks
MIN_CORNER_QUALITY = 0.01
MIN_CORNER_DISTANCE_PX = 6


@dataclass(frozen=True)
class OdometryStep:
    """The camera's motion between the frames taken at ``t0`` and ``t1`` (s, the loop's clock)."""

    t0: float
    t1: float
    motion: PlanarMotion

    @property
    def dt(self) -> float:
        return self.t1 - self.t0

    @property
    def speed_mps(self) -> float:
        """The mean speed along the camera's forward axis (negative: reversing)."""
        return self.motion.forward_m / self.dt

    @property
    def speed_sigma_mps(self) -> float:
        """Its standard deviation from the fit's residuals alone (see the adapter for the
        stated sigma)."""
        return math.sqrt(max(float(self.motion.cov[0, 0]), 0.0)) / self.dt


class VisualOdometry:
    """One camera's odometry: ``step(frame, t)`` per frame, in time order. ``height_m``: the
    camera's centre above the ground; ``pitch_deg`` / ``roll_deg``: its mounting (see
    :mod:`.ground_plane`). Counts why steps gave no motion in ``counts``."""

    def __init__(self, intrinsics: CameraIntrinsics, height_m: float, pitch_deg: float = 0.0, roll_deg: float = 0.0,
                 max_features: int = 200, min_points: int = 30, max_gap_s: float = 0.5, max_rms_px: float = 2.0,
                 huber_px: float = 0.5):
        if not (math.isfinite(height_m) and height_m > 0):
            raise ValueError(f"visual odometry needs the camera's height above the ground, not {height_m!r}")
        self.intrinsics = intrinsics
        self.height_m = float(height_m)
        self.normal = ground_normal(pitch_deg, roll_deg)
        self.max_features, self.min_points, self.max_gap_s = int(max_features), int(min_points), float(max_gap_s)
        self.max_rms_px, self.huber = float(max_rms_px), float(huber_px) / intrinsics.fx
        self._k = intrinsics.matrix
        self._dist = np.array(intrinsics.distortion, float)
        self.mask = self._ground_mask()
        self._prev: tuple[float, np.ndarray] | None = None
        self.counts: Counter = Counter()

    def _ground_mask(self) -> np.ndarray:
        """The pixels whose rays meet the ground within range (255), the rest 0."""
        w, h = self.intrinsics.width, self.intrinsics.height
        u, v = np.meshgrid(np.arange(w, dtype=np.float64) + 0.5, np.arange(h, dtype=np.float64) + 0.5)
        xy = self._normalise(np.column_stack([u.ravel(), v.ravel()]))
        _, ok = back_project(xy, self.height_m, self.normal)
        mask = (ok.reshape(h, w) * 255).astype(np.uint8)
        if not mask.any():
            raise ValueError(f"a camera {self.height_m:.2f} m up at this pitch sees no ground within range")
        return mask

    def _normalise(self, px: np.ndarray) -> np.ndarray:
        """Continuous pixel coordinates to undistorted normalised image coordinates."""
        pts = np.asarray(px, np.float64).reshape(-1, 1, 2)
        return cv2.undistortPoints(pts, self._k, self._dist).reshape(-1, 2)

    def reset(self) -> None:
        """Forget the previous frame (the next step starts a new pair)."""
        self._prev = None

    def step(self, frame, t: float) -> OdometryStep | None:
        """The motion since the previous frame (a BGR or grey image, or JPEG bytes, taken at ``t``
        s); None for the first frame, after a gap, or where the ground does not fix it (counted)."""
        gray = _grey(frame)
        if gray.shape != (self.intrinsics.height, self.intrinsics.width):
            raise ValueError(f"a {gray.shape[1]}x{gray.shape[0]} frame; the intrinsics are of "
                             f"{self.intrinsics.width}x{self.intrinsics.height}")
        prev, self._prev = self._prev, (t, gray)
        if prev is None:
            return None
        t0, g0 = prev
        if not 0.0 < t - t0 <= self.max_gap_s:
            self.counts["gap"] += 1
            return None
        motion = self._motion(g0, gray)
        if motion is None:
            return None
        self.counts["steps"] += 1
        return OdometryStep(t0, t, motion)

    @staticmethod
    def _refine(g0: np.ndarray, g1: np.ndarray, a: np.ndarray, h: np.ndarray):
        """The tracks ``a`` again, against frame 2 warped onto frame 1 by the ground's homography
        ``h``: the ground's patches no longer grow and shear between the two (which biases a
        tracker of translations towards short flows: 1.3 % of the speed on simulated drives), so
        only the residual motion is tracked. (start points, end points, inliers of the refined
        homography), or Nones."""
        size = (g0.shape[1], g0.shape[0])
        warped = cv2.warpPerspective(g1, h, size, flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
        p0 = a.reshape(-1, 1, 2).astype(np.float32)
        r, st, _ = cv2.calcOpticalFlowPyrLK(g0, warped, p0, p0.copy(), winSize=LK_WINDOW, maxLevel=1,
                                            flags=cv2.OPTFLOW_USE_INITIAL_FLOW)
        ok = st.ravel() == 1
        if ok.sum() < 6:
            return None, None, None
        b = cv2.perspectiveTransform(r[ok].astype(np.float64), h).reshape(-1, 2)
        _, inliers = cv2.findHomography(a[ok], b, cv2.RANSAC, REFINED_PX)
        if inliers is None:
            return None, None, None
        return a[ok], b, inliers

    def _motion(self, g0: np.ndarray, g1: np.ndarray) -> PlanarMotion | None:
        p0 = cv2.goodFeaturesToTrack(g0, self.max_features, MIN_CORNER_QUALITY, MIN_CORNER_DISTANCE_PX, mask=self.mask)
        if p0 is None or len(p0) < self.min_points:
            self.counts["few_corners"] += 1
            return None
        p1, st, _ = cv2.calcOpticalFlowPyrLK(g0, g1, p0, None, winSize=LK_WINDOW, maxLevel=LK_LEVELS)
        back, st_b, _ = cv2.calcOpticalFlowPyrLK(g1, g0, p1, None, winSize=LK_WINDOW, maxLevel=LK_LEVELS)
        ok = (st.ravel() == 1) & (st_b.ravel() == 1) & (np.linalg.norm((back - p0).reshape(-1, 2), axis=1) < BACK_CHECK_PX)
        a, b = p0.reshape(-1, 2)[ok], p1.reshape(-1, 2)[ok]
        if len(a) < self.min_points:
            self.counts["few_tracks"] += 1
            return None
        h, inliers = cv2.findHomography(a, b, cv2.RANSAC, HOMOGRAPHY_PX)
        if inliers is None or h is None:
            self.counts["no_plane"] += 1
            return None
        a, b, inliers = self._refine(g0, g1, a, h)
        if a is None:
            self.counts["no_plane"] += 1
            return None
        keep = inliers.ravel() == 1
        xy0, xy1 = self._normalise(a[keep] + 0.5), self._normalise(b[keep] + 0.5)
        pts, hit = back_project(xy0, self.height_m, self.normal)
        if len(pts) < self.min_points:
            self.counts["few_ground_points"] += 1
            return None
        motion = solve_planar_motion(pts, xy1[hit], self.normal, huber=self.huber)
        if motion is None:
            self.counts["no_solution"] += 1
            return None
        if motion.rms * self.intrinsics.fx > self.max_rms_px:
            self.counts["poor_fit"] += 1
            return None
        return motion


def _grey(frame) -> np.ndarray:
    if isinstance(frame, (bytes, bytearray, memoryview)):
        img = cv2.imdecode(np.frombuffer(frame, np.uint8), cv2.IMREAD_GRAYSCALE)
        if img is None:
            raise ValueError("a camera frame that does not decode")
        return img
    img = np.asarray(frame)
    if img.ndim == 3:
        return cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    return img
