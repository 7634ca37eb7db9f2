"""Frame-to-frame visual odometry on the ground plane: corners on the ground in one frame,
tracked into the next (pyramidal Lucas-Kanade, checked backwards), the tracks that one plane's
homography explains (RANSAC: pedestrians, cars and facades left out), tracked again against the
next frame warped onto the first by that homography (the ground's patches then keep their shape),
then the camera's planar motion from them (:mod:`.ground_plane`), metric through the camera's
height.

A slow camera sees the ground move far between frames, and paving repeats: Lucas-Kanade from
rest then locks onto the joint a tile or two short of the true one, and the ground's homography
explains the aliased tracks as well as the true ones (at 2 frames/s on simulated paving, one step
in nine was 0.3 to 1.2 m/s slow). Where the motion to find is that large, the tracks are also
started from seeds: the previous step's motion, and forward displacements from rest to
``max_speed_mps`` (each turned by the previous step's yaw). Of the motions found, the one whose
homography warps the next frame onto the first most closely over the ground is taken (mean
absolute grey difference): an aliased motion puts each tile onto its neighbour, whose tone and
grain differ.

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
from .ground_plane import PlanarMotion, back_project, ground_normal, image_after, solve_planar_motion

LK_WINDOW = (15, 15)
LK_LEVELS = 3
BACK_CHECK_PX = 0.5         # a track whose backward track misses its start by more: dropped
HOMOGRAPHY_PX = 1.5         # RANSAC threshold of the ground's homography (first tracks)
REFINED_PX = 1.0            # ... and of the refined tracks
MIN_CORNER_QUALITY = 0.01
MIN_CORNER_DISTANCE_PX = 6
SEED_FLOW_PX = 8.0          # below this median corner flow at max_speed_mps (or the prior's), no seeds:
                            # LK from rest finds the motion (10 frames/s: about 3 px a frame)
SEED_SPACING_PX = 6.0       # the forward seeds' spacing, in median corner flow (LK's reach at two levels)
SEED_LEVELS = 1             # pyramid levels above the base a seeded track searches
PRIOR_SCALE = (0.25, 4.0)   # the previous step's motion is scaled to this pair's interval within these
SAME_END_PX = 0.05          # a seed whose tracks (the same ones) end within this of an earlier try's: the same
MIN_COMPARED_PX = 500       # ground pixels both frames see, for the warp's comparison


@dataclass(frozen=True)
class OdometryStep:
    """The camera's motion between the frames taken at ``t0`` and ``t1`` (s, the loop's clock);
    ``seeded``: its tracks were started from a seed, not from rest."""

    t0: float
    t1: float
    motion: PlanarMotion
    seeded: bool = False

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
    :mod:`.ground_plane`); ``max_speed_mps``: the fastest the robot drives (the seeds' reach).
    Counts why steps gave no motion in ``counts``."""

    def __init__(self, intrinsics: CameraIntrinsics, height_m: float, pitch_deg: float = 0.0, roll_deg: float = 0.0,
                 max_features: int = 200, min_points: int = 30, max_gap_s: float = 0.5, max_rms_px: float = 2.0,
                 huber_px: float = 0.5, max_speed_mps: float = 2.0):
        if not (math.isfinite(height_m) and height_m > 0):
            raise ValueError(f"visual odometry needs the camera's height above the ground, not {height_m!r}")
        self.intrinsics = intrinsics
        self.height_m = float(height_m)
        self.normal = ground_normal(pitch_deg, roll_deg)
        self.max_features, self.min_points, self.max_gap_s = int(max_features), int(min_points), float(max_gap_s)
        self.max_rms_px, self.huber = float(max_rms_px), float(huber_px) / intrinsics.fx
        self.max_speed_mps = float(max_speed_mps)
        self._k = intrinsics.matrix
        self._dist = np.array(intrinsics.distortion, float)
        self.mask = self._ground_mask()
        self._whole = np.full_like(self.mask, 255)     # a frame's every pixel (what a warp of it still covers)
        self._prev: tuple[float, np.ndarray] | None = None
        self._last: OdometryStep | None = None      # the newest step, if it ended at the next pair's start
        self.counts: Counter = Counter()
        self.seeded_steps = 0                       # steps whose motion came from a seed, not from rest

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
        self._last = None

    def step(self, frame, t: float) -> OdometryStep | None:
        """The motion since the previous frame (a BGR or grey image, or JPEG bytes, taken at ``t``
        s); None for the first frame, after a gap, or where the ground does not fix it (counted)."""
        gray = _grey(frame)
        if gray.shape != (self.intrinsics.height, self.intrinsics.width):
            raise ValueError(f"a {gray.shape[1]}x{gray.shape[0]} frame; the intrinsics are of "
                             f"{self.intrinsics.width}x{self.intrinsics.height}")
        prev, self._prev = self._prev, (t, gray)
        last, self._last = self._last, None
        if prev is None:
            return None
        t0, g0 = prev
        if not 0.0 < t - t0 <= self.max_gap_s:
            self.counts["gap"] += 1
            return None
        found = self._motion(g0, gray, last, t - t0)       # last: the step that ended at t0, or None
        if found is None:
            return None
        self.counts["steps"] += 1
        self.seeded_steps += found[1]
        self._last = OdometryStep(t0, t, *found)
        return self._last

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

    def _motion(self, g0: np.ndarray, g1: np.ndarray, prior: OdometryStep | None,
                dt: float) -> tuple[PlanarMotion, bool] | None:
        """(the motion between the two frames, whether a seed found it) (``dt`` s apart; ``prior``
        the step just before, or None), or None with the reason counted (the track from rest's,
        where no seed gave one)."""
        p0 = cv2.goodFeaturesToTrack(g0, self.max_features, MIN_CORNER_QUALITY, MIN_CORNER_DISTANCE_PX, mask=self.mask)
        if p0 is None or len(p0) < self.min_points:
            self.counts["few_corners"] += 1
            return None
        p0 = p0.reshape(-1, 2)
        ends: list[tuple[np.ndarray, np.ndarray]] = []
        tracked = [self._track(g0, g1, p0, None, ends)]
        tracked += [self._track(g0, g1, p0, s, ends) for s in self._seeds(p0, prior, dt)]
        reason = tracked[0] if isinstance(tracked[0], str) else None
        kept = [(self._mismatch(g0, g1, t[2]) if len(tracked) > 1 else 0.0, i, t)
                for i, t in enumerate(tracked) if not isinstance(t, str)]
        for _, i, (a, b, _) in sorted(kept, key=lambda k: k[:2]):      # the closest warp first
            motion = self._solve(a, b)
            if not isinstance(motion, str):
                return motion, i > 0
            if i == 0:
                reason = motion
        self.counts[reason] += 1
        return None

    def _seeds(self, p0: np.ndarray, prior: OdometryStep | None, dt: float) -> list[np.ndarray]:
        """Start points in the next frame for the corners ``p0`` (continuous pixels less 0.5, as
        OpenCV's): under the prior's motion scaled to ``dt``, then under forward displacements from
        rest to ``max_speed_mps * dt``, ``SEED_SPACING_PX`` apart in the corners' median flow, turned
        by the prior's yaw. None (an empty list) where the largest of those flows is below
        ``SEED_FLOW_PX``. A corner off the ground, or one the motion drives past, keeps its own
        place as its seed. Only forward: a robot reversing past a slow camera is not seeded."""
        pts, hit = back_project(self._normalise(p0 + 0.5), self.height_m, self.normal)
        if hit.sum() < self.min_points:
            return []
        k = min(max(dt / prior.dt, PRIOR_SCALE[0]), PRIOR_SCALE[1]) if prior is not None else 0.0
        yaw = prior.motion.yaw_rad * k if prior is not None else 0.0
        on_ground = np.flatnonzero(hit)

        def seed(forward_m: float, right_m: float) -> np.ndarray:
            xy = image_after(pts, forward_m, right_m, yaw, self.normal)
            seen = np.all(np.isfinite(xy), axis=1)
            out = p0.copy()
            if seen.any():
                uv, _ = cv2.projectPoints(np.column_stack([xy[seen], np.ones(int(seen.sum()))]), np.zeros(3),
                                          np.zeros(3), self._k, self._dist)
                out[on_ground[seen]] = uv.reshape(-1, 2) - 0.5
            return out

        def flow(s: np.ndarray) -> float:
            return float(np.median(np.linalg.norm(s[hit] - p0[hit], axis=1)))

        reach = self.max_speed_mps * dt
        seeds = [seed(prior.motion.forward_m * k, prior.motion.right_m * k)] if prior is not None else []
        fastest = seed(reach, 0.0)
        farthest = flow(fastest)
        if max([farthest] + [flow(s) for s in seeds]) < SEED_FLOW_PX:
            return []
        n = max(int(math.ceil(farthest / SEED_SPACING_PX)), 1)
        return seeds + [seed(reach * i / n, 0.0) for i in range(1, n)] + [fastest]

    def _mismatch(self, g0: np.ndarray, g1: np.ndarray, hom: np.ndarray) -> float:
        """The mean absolute grey difference between frame 1 and frame 2 warped onto it by the
        ground's homography ``hom``, over the ground pixels both see (inf where too few)."""
        size = (g0.shape[1], g0.shape[0])
        warped = cv2.warpPerspective(g1, hom, size, flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
        seen = cv2.warpPerspective(self._whole, hom, size, flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP)
        both = (seen > 0) & (self.mask > 0)
        if int(both.sum()) < MIN_COMPARED_PX:
            return math.inf
        return float(np.mean(np.abs(warped[both].astype(np.float32) - g0[both].astype(np.float32))))

    def _track(self, g0: np.ndarray, g1: np.ndarray, p0: np.ndarray, seed: np.ndarray | None, ends: list):
        """The corners ``p0`` tracked into ``g1``, from rest through the whole pyramid (``seed``
        None) or from ``seed`` through ``SEED_LEVELS``, and the tracks that the ground's homography
        explains: (start points, end points, that homography), or the reason there are none (a
        ``counts`` key; "same" where the tracks ended where an earlier try's did, ``ends``)."""
        start = p0.reshape(-1, 1, 2).astype(np.float32)
        if seed is None:
            p1, st, _ = cv2.calcOpticalFlowPyrLK(g0, g1, start, None, winSize=LK_WINDOW, maxLevel=LK_LEVELS)
            back, st_b, _ = cv2.calcOpticalFlowPyrLK(g1, g0, p1, None, winSize=LK_WINDOW, maxLevel=LK_LEVELS)
        else:
            p1, st, _ = cv2.calcOpticalFlowPyrLK(g0, g1, start, seed.reshape(-1, 1, 2).astype(np.float32),
                                                 winSize=LK_WINDOW, maxLevel=SEED_LEVELS,
                                                 flags=cv2.OPTFLOW_USE_INITIAL_FLOW)
            back, st_b, _ = cv2.calcOpticalFlowPyrLK(g1, g0, p1, start.copy(), winSize=LK_WINDOW,
                                                     maxLevel=SEED_LEVELS, flags=cv2.OPTFLOW_USE_INITIAL_FLOW)
        ok = (st.ravel() == 1) & (st_b.ravel() == 1) & (np.linalg.norm((back - start).reshape(-1, 2), axis=1) < BACK_CHECK_PX)
        a, b = p0[ok], p1.reshape(-1, 2)[ok]
        if len(a) < self.min_points:
            return "few_tracks"
        if any(np.array_equal(ok, k) and np.max(np.linalg.norm(b - e, axis=1)) < SAME_END_PX for e, k in ends):
            return "same"
        ends.append((b, ok))
        h, inliers = cv2.findHomography(a, b, cv2.RANSAC, HOMOGRAPHY_PX)
        if inliers is None or h is None:
            return "no_plane"
        a, b, inliers = self._refine(g0, g1, a, h)
        if a is None:
            return "no_plane"
        keep = inliers.ravel() == 1
        fitted = cv2.findHomography(a[keep], b[keep], 0)[0] if keep.sum() >= 4 else None   # their own plane
        return a[keep], b[keep], (fitted if fitted is not None else h)

    def _solve(self, a: np.ndarray, b: np.ndarray):
        """The planar motion that takes the ground tracks' start points ``a`` to their ends ``b``
        (pixels), or the reason there is none."""
        xy0, xy1 = self._normalise(a + 0.5), self._normalise(b + 0.5)
        pts, hit = back_project(xy0, self.height_m, self.normal)
        if len(pts) < self.min_points:
            return "few_ground_points"
        motion = solve_planar_motion(pts, xy1[hit], self.normal, huber=self.huber)
        if motion is None:
            return "no_solution"
        if motion.rms * self.intrinsics.fx > self.max_rms_px:
            return "poor_fit"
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
