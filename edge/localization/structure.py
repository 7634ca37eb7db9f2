"""Localization against a map's structure: a query image's SIFT features matched to the map's 3D
points (2D-3D), the camera's pose solved by PnP with RANSAC and refined, its covariance from the
reprojection residuals.

The map's points are what ``edge map build`` reconstructed from the survey keyframes (COLMAP,
:mod:`edge_tools.mapping.sfm`), stored with the robot's own descriptors. Which points are
candidates is chosen by keyframes (those near a prior: the filter's position, or the keyframes a
place match found); the pose itself is computed from the matches alone, never from the prior.

Frames: ENU metres of the map's datum (up from the datum's height); headings degrees clockwise
from true north; the camera x right, y down, z forward; pixel coordinates continuous (the
top-left pixel's centre at 0.5, 0.5).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ..angles import wrap_180

DESCRIPTOR_BYTES = 128
# OpenCV's default (0.04) finds about 200 features in a 320 x 240 street view; 0.015 about 450
CONTRAST_THRESHOLD = 0.015


class SiftFeatures:
    """OpenCV SIFT with COLMAP's descriptor convention (L1-root normalised, times 512, as bytes),
    so the map builder's and the robot's descriptors are the same."""

    def __init__(self, features: int = 1000, contrast: float = CONTRAST_THRESHOLD):
        self.sift = cv2.SIFT_create(nfeatures=features, contrastThreshold=contrast)

    def detect(self, grey: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Points (n, 2) px (continuous), descriptors (n, 128) uint8, scales (n,) px, orientations
        (n,) rad of a grey (or BGR) image."""
        if grey.ndim == 3:
            grey = cv2.cvtColor(grey, cv2.COLOR_BGR2GRAY)
        kps, desc = self.sift.detectAndCompute(grey, None)
        if desc is None or not kps:
            z = np.zeros(0, np.float32)
            return np.zeros((0, 2), np.float32), np.zeros((0, DESCRIPTOR_BYTES), np.uint8), z, z
        pts = np.array([k.pt for k in kps], np.float32) + 0.5
        d = desc.astype(np.float32)
        d /= np.maximum(d.sum(axis=1, keepdims=True), 1e-9)
        d = np.clip(np.round(512.0 * np.sqrt(d)), 0, 255).astype(np.uint8)
        scale = np.array([k.size / 2.0 for k in kps], np.float32)
        angle = np.radians(np.array([k.angle for k in kps], np.float32))
        return pts, d, scale, angle


def camera_heading_deg(cam_from_world: np.ndarray) -> float:
    """The heading (deg clockwise from north) of a camera's optical axis, from its rotation
    (3x3, world ENU to camera)."""
    z = np.asarray(cam_from_world)[2]          # the optical axis in the world
    return float(math.degrees(math.atan2(z[0], z[1])) % 360.0)


def tilt_deg(cam_from_world: np.ndarray) -> tuple[float, float]:
    """(pitch, roll) of the camera in degrees: the optical axis above the horizon, and the image's
    x axis above the horizon (0, 0 for a level camera)."""
    r = np.asarray(cam_from_world)
    return (float(math.degrees(math.asin(np.clip(r[2, 2], -1, 1)))),
            float(math.degrees(math.asin(np.clip(-r[0, 2], -1, 1)))))


CAMERA_KEYS = ("fx", "fy", "cx", "cy", "width", "height")


def distortion_terms(camera: dict) -> list[float]:
    """OpenCV's five distortion terms (k1, k2, p1, p2, k3) of a camera dict (zeros where it states none)."""
    return [float(x) for x in (list(camera.get("distortion") or []) + [0.0] * 5)[:5]]


def _camera_of(values: np.ndarray) -> dict:
    v = [float(x) for x in values]
    cam = dict(zip(CAMERA_KEYS, v[:6]))
    cam["width"], cam["height"] = int(cam["width"]), int(cam["height"])
    return {**cam, "distortion": v[6:11]}


@dataclass
class StructureMap:
    """The 3D points of a map and which keyframes see them."""

    xyz: np.ndarray               # (p, 3) ENU m
    descriptors: np.ndarray       # (p, 128) uint8
    starts: np.ndarray            # (k + 1,) CSR into ``seen``
    seen: np.ndarray              # point indices, keyframe by keyframe
    keyframe_up_m: np.ndarray     # (k,) the reconstructed camera heights (nan: not registered)
    # (k,) one-sigma per axis (m) of where the map placed each keyframe's model (the survey
    # receiver's bias it keeps); None: not stated (a map built before it was), the map's own sigma
    keyframe_sigma_m: np.ndarray | None = None
    # (k,) which of the map's models placed each keyframe (-1: none); None: not stated (a map
    # built before it was): then no fix names its model, and the filter holds no map offset
    keyframe_model: np.ndarray | None = None
    # the camera the points were reconstructed with, where it is not the map's own (a camera the
    # map build refined, ``edge map build --refine-intrinsics``): fx, fy, cx, cy, width, height and
    # OpenCV's distortion (k1, k2, p1, p2, k3); None: the map's camera
    camera: dict | None = None

    def __post_init__(self):
        self.point_model = None           # (p,) each point's model, where the map states them
        self._model_sigma: dict[int, float] = {}   # each model's placement sigma (m), where stated
        if self.keyframe_model is not None:
            self.point_model = np.full(len(self.xyz), -1, np.int32)
            for k, m in enumerate(self.keyframe_model):
                self.point_model[self.seen[self.starts[k]:self.starts[k + 1]]] = m
                if m >= 0 and self.keyframe_sigma_m is not None and np.isfinite(self.keyframe_sigma_m[k]):
                    self._model_sigma.setdefault(int(m), float(self.keyframe_sigma_m[k]))

    def save(self, path) -> Path:
        path = Path(path)
        extra = {} if self.keyframe_sigma_m is None else {"keyframe_sigma_m": self.keyframe_sigma_m}
        if self.keyframe_model is not None:
            extra["keyframe_model"] = self.keyframe_model
        if self.camera is not None:
            extra["camera"] = np.array([self.camera[k] for k in CAMERA_KEYS] + distortion_terms(self.camera), np.float64)
        np.savez_compressed(path, xyz=self.xyz.astype(np.float32), descriptors=self.descriptors,
                            starts=self.starts, seen=self.seen, keyframe_up_m=self.keyframe_up_m, **extra)
        return path

    @classmethod
    def load(cls, path) -> StructureMap:
        with np.load(path, allow_pickle=False) as z:
            return cls(z["xyz"].astype(np.float64), z["descriptors"], z["starts"], z["seen"],
                       z["keyframe_up_m"].astype(np.float64),
                       z["keyframe_sigma_m"].astype(np.float64) if "keyframe_sigma_m" in z.files else None,
                       z["keyframe_model"].astype(np.int32) if "keyframe_model" in z.files else None,
                       _camera_of(z["camera"]) if "camera" in z.files else None)

    @classmethod
    def from_lists(cls, xyz, descriptors, seen_by: list[np.ndarray], keyframe_up_m,
                   keyframe_sigma_m=None, keyframe_model=None, camera: dict | None = None) -> StructureMap:
        starts = np.concatenate([[0], np.cumsum([len(s) for s in seen_by])]).astype(np.int64)
        seen = np.concatenate(seen_by).astype(np.int32) if seen_by else np.zeros(0, np.int32)
        return cls(np.asarray(xyz, np.float64), np.asarray(descriptors, np.uint8), starts, seen,
                   np.asarray(keyframe_up_m, np.float64),
                   None if keyframe_sigma_m is None else np.asarray(keyframe_sigma_m, np.float64),
                   None if keyframe_model is None else np.asarray(keyframe_model, np.int32), camera)

    def placement_sigma_m(self, keyframes) -> float | None:
        """The median placement sigma (m, per axis) of the given keyframes' models; None where
        the map does not state it."""
        if self.keyframe_sigma_m is None or len(keyframes) == 0:
            return None
        s = self.keyframe_sigma_m[np.asarray(keyframes, np.int64)]
        s = s[np.isfinite(s)]
        return float(np.median(s)) if len(s) else None

    def model_sigma_m(self, model: int) -> float | None:
        """The placement sigma (m, per axis) of one of the map's models; None where not stated."""
        return self._model_sigma.get(model)

    def points_of(self, keyframes) -> np.ndarray:
        if len(keyframes) == 0:
            return np.zeros(0, np.int64)
        return np.unique(np.concatenate([self.seen[self.starts[k]:self.starts[k + 1]] for k in keyframes]))

    def __len__(self) -> int:
        return len(self.xyz)


@dataclass(frozen=True)
class StructureFix:
    east_m: float                # the camera's centre
    north_m: float
    up_m: float
    heading_deg: float           # of its optical axis, true
    covariance: np.ndarray       # (3, 3): east m, north m, heading deg
    inliers: int
    matches: int
    pitch_deg: float
    roll_deg: float
    rms_px: float
    model: int = -1              # the map model most inliers belong to (-1: the map does not say)

    @property
    def sigma_m(self) -> float:
        return float(math.sqrt(max(self.covariance[0, 0], self.covariance[1, 1])))

    @property
    def sigma_heading_deg(self) -> float:
        return float(math.sqrt(self.covariance[2, 2]))


@dataclass(frozen=True)
class StructureConfig:
    ratio: float = 0.8               # Lowe's ratio test
    min_inliers: int = 20            # PnP inliers a fix needs
    min_inlier_ratio: float = 0.25   # of the ratio-tested matches
    reprojection_px: float = 3.0     # RANSAC inlier threshold
    max_tilt_deg: float = 20.0       # a pose pitched or rolled further is not the robot's
    max_height_error_m: float = 1.0  # against the keyframes' camera height
    pixel_sigma_floor: float = 0.7   # px: the residual sigma is at least this
    features: int = 1000
    # the search without a prior (:meth:`StructureLocalizer.candidates_anywhere`)
    vote_ratio: float = 0.9          # a feature votes where its nearest map point beats the second by this
    vote_neighbours: int = 3         # a voted place: a keyframe and this many survey neighbours either side
    vote_places: int = 2             # the best voted places tried, in order


def _pose_outputs(rvec: np.ndarray, tvec: np.ndarray) -> np.ndarray:
    r, _ = cv2.Rodrigues(rvec)
    c = -r.T @ tvec.reshape(3)
    return np.array([c[0], c[1], camera_heading_deg(r)])


class StructureLocalizer:
    def __init__(self, structure: StructureMap, camera: dict, cfg: StructureConfig | None = None):
        """``camera``: the map's (fx, fy, cx, cy, width, height). The structure's own camera, where
        it states one, is used instead, its distortion with it; a structure that states none was
        reconstructed as a pinhole (every map built before 2026-12-25), so the map camera's
        distortion is not applied to it."""
        self.map = structure
        self.cfg = cfg or StructureConfig()
        camera = structure.camera or {**camera, "distortion": [0.0] * 5}
        self.k = np.array([[camera["fx"], 0, camera["cx"]], [0, camera["fy"], camera["cy"]], [0, 0, 1]], np.float64)
        d = distortion_terms(camera)
        self.dist = np.array(d, np.float64) if any(d) else None    # None: a pinhole (OpenCV's fast path)
        self.width = int(camera["width"])
        self.sift = SiftFeatures(self.cfg.features)
        self.matcher = cv2.BFMatcher(cv2.NORM_L2)
        self._desc = structure.descriptors.astype(np.float32)
        self._index = None                      # every map point's descriptor (built on the first search)
        self._keyframe_of_seen = np.repeat(np.arange(len(structure.starts) - 1), np.diff(structure.starts))

    def candidates_anywhere(self, desc: np.ndarray) -> list[np.ndarray]:
        """Keyframe sets to try without a prior, the best first: each feature's nearest map point
        (of all of them; an approximate k-d tree search) votes for the keyframes that see it, where
        it is nearer than ``vote_ratio`` times the second nearest; a place is a window of
        ``vote_neighbours`` survey neighbours either side, scored by the votes it holds, and the
        ``vote_places`` best that do not overlap are returned. The pose is still the PnP's: the vote
        only says where to look. (On the shipped street's repeat drives it names the candidates
        that fix a pose more often than the keyframes nearest the true position do, in half the
        time of a place search.)"""
        c, k = self.cfg, len(self.map.starts) - 1
        if len(desc) < 2 or len(self.map) < 2 or k == 0:
            return []
        if self._index is None:
            cv2.setRNGSeed(0)                   # the trees' random splits: the same search on every run
            self._index = cv2.flann_Index(self._desc, {"algorithm": 1, "trees": 4})
        idx, dist = self._index.knnSearch(desc.astype(np.float32), 2, params={"checks": 32})
        ok = (idx[:, 0] >= 0) & (dist[:, 0] < c.vote_ratio ** 2 * dist[:, 1])    # squared L2 distances
        voted = np.zeros(len(self.map), bool)
        voted[idx[ok, 0]] = True
        votes = np.bincount(self._keyframe_of_seen[voted[self.map.seen]], minlength=k).astype(np.float64)
        w = c.vote_neighbours
        score = np.convolve(votes, np.ones(2 * w + 1), mode="same")
        out = []
        for _ in range(c.vote_places):
            best = int(np.argmax(score))
            if score[best] < c.min_inliers:     # fewer votes than a fix needs inliers
                break
            out.append(np.arange(max(best - w, 0), min(best + w + 1, k)))
            score[max(best - 2 * w, 0):best + 2 * w + 1] = 0.0
        return out

    def features(self, image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """An image's SIFT points (n, 2) px (continuous, in the map camera's pixels: the image
        is resized to its width) and descriptors (n, 128) uint8, for :meth:`solve`."""
        if image.shape[1] != self.width:
            h = round(image.shape[0] * self.width / image.shape[1])
            image = cv2.resize(image, (self.width, h), interpolation=cv2.INTER_AREA)
        pts, desc, _, _ = self.sift.detect(image)
        return pts, desc

    def solve(self, pts: np.ndarray, desc: np.ndarray, keyframes) -> StructureFix | None:
        """The pose from features (points (n, 2) px, continuous; descriptors (n, 128) uint8)."""
        keyframes = np.asarray(keyframes, np.int64)
        return self._solve(pts, desc, keyframes, self.map.points_of(keyframes))

    def height_near(self, points: np.ndarray, keyframes: np.ndarray) -> float | None:
        """The camera height (m, up) of the place a pose's inliers were seen from: the median of
        the candidate keyframes' reconstructed heights, each weighted by how many of ``points``
        (map point indices) it sees; None where none of them has a height. Not the median of every
        candidate: a model of a real survey can bend (the GoPro clip's lens held as a pinhole), its
        cameras' reconstructed heights then run metres apart along a flat street, and a prior wide
        enough to name a whole short map would judge each end's pose by the middle's height."""
        keyframes = np.asarray(keyframes, np.int64)
        up = self.map.keyframe_up_m[keyframes]
        has = np.isfinite(up)
        if not has.any():
            return None
        inl = np.zeros(len(self.map), bool)
        inl[points] = True
        seen = np.array([int(inl[self.map.seen[self.map.starts[k]:self.map.starts[k + 1]]].sum())
                         for k in keyframes], np.float64)
        w = np.where(has, seen, 0.0)
        if w.sum() <= 0:
            return float(np.median(up[has]))
        order = np.argsort(up[has], kind="stable")
        u, cw = up[has][order], np.cumsum(w[has][order])
        half = 0.5 * cw[-1]              # the lower and upper weighted medians: the same unless half the
        lo, hi = np.searchsorted(cw, half), np.searchsorted(cw, half, side="right")   # weight lies each side
        return float(0.5 * (u[lo] + u[hi]))     # hi < len(u): the last cumulative weight exceeds half

    def _solve(self, pts: np.ndarray, desc: np.ndarray, keyframes: np.ndarray, cand: np.ndarray) -> StructureFix | None:
        c = self.cfg
        if len(cand) < c.min_inliers or len(desc) < c.min_inliers:
            return None
        pairs = self.matcher.knnMatch(desc.astype(np.float32), self._desc[cand], k=2)
        good = [(m[0].queryIdx, m[0].trainIdx) for m in pairs if len(m) == 2 and m[0].distance < c.ratio * m[1].distance]
        if len(good) < c.min_inliers:
            return None
        q = np.array([g[0] for g in good])
        point = cand[np.array([g[1] for g in good])]
        obj = self.map.xyz[point]
        img = pts[q].astype(np.float64)
        ok, rvec, tvec, inl = cv2.solvePnPRansac(obj, img, self.k, self.dist, iterationsCount=300,
                                                 reprojectionError=c.reprojection_px, confidence=0.999,
                                                 flags=cv2.SOLVEPNP_AP3P)
        if not ok or inl is None or len(inl) < c.min_inliers or len(inl) < c.min_inlier_ratio * len(good):
            return None
        inl = inl.ravel()
        # RANSAC's inliers are those of a minimal sample's pose; refined, the inliers are chosen
        # again by the refined pose (else the residuals are truncated and the covariance too small)
        for _ in range(2):
            rvec, tvec = cv2.solvePnPRefineLM(obj[inl], img[inl], self.k, self.dist, rvec, tvec)
            proj, _ = cv2.projectPoints(obj, rvec, tvec, self.k, self.dist)
            again = np.flatnonzero(np.linalg.norm(proj.reshape(-1, 2) - img, axis=1) < c.reprojection_px)
            if len(again) < c.min_inliers:
                return None
            inl = again
        rvec, tvec = cv2.solvePnPRefineLM(obj[inl], img[inl], self.k, self.dist, rvec, tvec)
        proj, jac = cv2.projectPoints(obj[inl], rvec, tvec, self.k, self.dist)
        res = (proj.reshape(-1, 2) - img[inl]).ravel()
        n = len(inl)
        rms = float(math.sqrt(np.mean(res ** 2)))
        if rms > c.reprojection_px:
            return None
        r, _ = cv2.Rodrigues(rvec)
        pitch, roll = tilt_deg(r)
        centre = -r.T @ tvec.reshape(3)
        ref_up = self.height_near(point[inl], keyframes)
        if abs(pitch) > c.max_tilt_deg or abs(roll) > c.max_tilt_deg or \
                (ref_up is not None and abs(centre[2] - ref_up) > c.max_height_error_m):
            return None
        # the pose's covariance: Gauss-Newton's (J^T J)^-1 of the reprojection residuals (their
        # own sigma, floored), carried to (east, north, heading) by the outputs' Jacobian
        s2 = max(float(res @ res) / max(2 * n - 6, 1), c.pixel_sigma_floor ** 2)
        j = jac[:, :6]
        try:
            cov_p = s2 * np.linalg.inv(j.T @ j)
        except np.linalg.LinAlgError:
            return None
        p0 = np.concatenate([rvec.ravel(), tvec.ravel()])
        g = np.zeros((3, 6))
        for i in range(6):
            d = np.zeros(6)
            d[i] = 1e-6
            hi = _pose_outputs(p0[:3] + d[:3], p0[3:] + d[3:])
            lo = _pose_outputs(p0[:3] - d[:3], p0[3:] - d[3:])
            diff = hi - lo
            diff[2] = wrap_180(diff[2])
            g[:, i] = diff / 2e-6
        cov = g @ cov_p @ g.T
        model = -1
        if self.map.point_model is not None:
            models = self.map.point_model[point[inl]]
            models = models[models >= 0]
            if len(models):
                model = int(np.bincount(models).argmax())
        return StructureFix(float(centre[0]), float(centre[1]), float(centre[2]), camera_heading_deg(r),
                            0.5 * (cov + cov.T), n, len(good), pitch, roll, rms, model)
