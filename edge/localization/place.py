"""Visual place recognition against the survey images: the images of the training set, with
their surveyed poses, become a database of ORB features; a query image is matched against
it, the best candidates are verified by the epipolar geometry (an essential matrix by RANSAC
with the camera intrinsics), and the verified neighbours give the position (inlier-weighted
mean of their positions) and the heading (each neighbour's heading turned by the relative
yaw: the median bearing difference of the matches the epipolar geometry keeps).

Frames: ENU metres of the survey's datum; headings degrees clockwise from true north. The
camera frame is x right, y down, z forward, so a yaw to the right is a rotation about -y.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

DESCRIPTOR_BYTES = 32


@dataclass
class PlaceMatch:
    index: int                 # database image
    inliers: int
    yaw_deg: float | None      # query heading minus database heading (deg), None if not recovered
    east_m: float
    north_m: float
    heading_deg: float         # the neighbour's heading turned by yaw_deg


@dataclass
class PlaceFix:
    east_m: float
    north_m: float
    heading_deg: float
    sigma_m: float             # per axis, before calibration
    sigma_heading_deg: float
    matches: list[PlaceMatch]

    @property
    def support(self) -> int:
        """Inliers of the neighbours that agree on this place."""
        return sum(m.inliers for m in self.matches)


class ORBFeatures:
    def __init__(self, features: int = 400, fast_threshold: int = 10):
        self.orb = cv2.ORB_create(nfeatures=features, fastThreshold=fast_threshold)

    def __call__(self, image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Keypoints (n, 2) px and descriptors (n, 32) uint8 of a BGR or grey image."""
        grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
        kps, desc = self.orb.detectAndCompute(grey, None)
        pts = np.array([k.pt for k in kps], np.float32).reshape(-1, 2)
        if desc is None:
            desc = np.zeros((0, DESCRIPTOR_BYTES), np.uint8)
        return pts, desc


class PlaceDatabase:
    """Keypoints, descriptors and poses of the survey images."""

    def __init__(self, points: np.ndarray, descriptors: np.ndarray, owner: np.ndarray, poses: np.ndarray,
                 names: list[str], camera: dict, features: int):
        self.points, self.descriptors, self.owner = points, descriptors, owner
        self.poses = poses                      # (m, 3): east m, north m, true heading deg
        self.names = names
        self.camera = camera
        self.features = features
        self.starts = np.searchsorted(owner, np.arange(len(poses) + 1))

    @classmethod
    def build(cls, images, poses, camera: dict, features: int = 400, progress=None) -> PlaceDatabase:
        """``images``: paths, or (name, image array) pairs (keyframes already decoded)."""
        extract = ORBFeatures(features)
        pts, desc, owner, names = [], [], [], []
        for i, item in enumerate(images):
            if isinstance(item, tuple):
                name, img = item
            else:
                name, img = Path(item).name, cv2.imread(str(item), cv2.IMREAD_GRAYSCALE)
                if img is None:
                    raise OSError(f"{item}: cannot read the image")
            p, d = extract(img)
            pts.append(p)
            desc.append(d)
            owner.append(np.full(len(d), i, np.int32))
            names.append(str(name))
            if progress and (i + 1) % 200 == 0:
                progress(f"  place database: {i + 1}/{len(images)} images")
        return cls(np.concatenate(pts), np.concatenate(desc), np.concatenate(owner), np.asarray(poses, np.float64),
                   names, camera, features)

    def save(self, path) -> Path:
        path = Path(path)
        np.savez_compressed(path, points=self.points.astype(np.float32), descriptors=self.descriptors,
                            owner=self.owner, poses=self.poses, names=np.array(self.names),
                            camera=np.array([self.camera[k] for k in ("fx", "fy", "cx", "cy", "width", "height")]),
                            features=self.features)
        return path

    @classmethod
    def load(cls, path) -> PlaceDatabase:
        with np.load(path, allow_pickle=False) as z:
            cam = dict(zip(("fx", "fy", "cx", "cy", "width", "height"), z["camera"].tolist()))
            return cls(z["points"].astype(np.float32), z["descriptors"], z["owner"], z["poses"],
                       [str(n) for n in z["names"]], cam, int(z["features"]))

    def image(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        a, b = self.starts[i], self.starts[i + 1]
        return self.points[a:b], self.descriptors[a:b]

    def __len__(self) -> int:
        return len(self.poses)


def relative_yaw_deg(pts_db: np.ndarray, pts_q: np.ndarray, k: np.ndarray) -> tuple[float | None, int]:
    """Yaw (deg, clockwise seen from above) of the query camera relative to the database
    camera from matched points, and the number of geometrically consistent matches; (None,
    0) when no epipolar geometry explains them.

    The consistent matches are the inliers of an essential matrix (MAGSAC), or of a
    homography where that holds more (a camera that only turned, or a flat facade). The yaw
    is the median difference of their bearings, atan((u - cx) / fx): exact for a turn in
    place, and biased by parallax only as far as the translation is small against the
    scene's depth. On the simulated test set it beats the rotation of the decomposed
    essential matrix (median 1.3 against 2.0 degrees, 95th percentile 15 against 75), which
    the short baselines and planar facades make ambiguous."""
    if len(pts_db) < 8:
        return None, 0
    mask_e, mask_h = None, None
    try:
        e, m = cv2.findEssentialMat(pts_db, pts_q, k, cv2.USAC_MAGSAC, 0.999, 1.0)
        if e is not None and e.shape[0] >= 3:
            mask_e = m.ravel().astype(bool)
    except cv2.error:                       # degenerate point sets
        pass
    try:
        h, m = cv2.findHomography(pts_db, pts_q, cv2.RANSAC, 1.5)
        if h is not None:
            mask_h = m.ravel().astype(bool)
    except cv2.error:
        pass
    masks = [mk for mk in (mask_e, mask_h) if mk is not None]
    if not masks:
        return None, 0
    inl = max(masks, key=lambda mk: int(mk.sum()))
    if inl.sum() < 5:
        return None, 0
    fx, cx = k[0, 0], k[0, 2]
    b_db = np.degrees(np.arctan((pts_db[inl, 0] - cx) / fx))
    b_q = np.degrees(np.arctan((pts_q[inl, 0] - cx) / fx))
    return float(np.median(b_db - b_q)), int(inl.sum())


class PlaceRecognizer:
    """Queries a :class:`PlaceDatabase`: every query descriptor's nearest database descriptor
    (an LSH index, Hamming distance below ``vote_distance``) votes for its image; the
    ``candidates`` most voted are verified by ratio-tested matching and the epipolar geometry.
    (A bag of 512 visual words shortlisted worse: the right place among the first 10 for 73 %
    of test images, against 90 % for these votes.)"""

    def __init__(self, db: PlaceDatabase, *, candidates: int = 6, min_inliers: int = 15, ratio: float = 0.8,
                 use: int = 3, vote_distance: int = 64, cluster_m: float = 15.0, shortlist_candidates: int = 5):
        self.db = db
        self.shortlist_candidates = shortlist_candidates
        self.extract = ORBFeatures(db.features)
        self.index = cv2.flann_Index(db.descriptors, {"algorithm": 6, "table_number": 6, "key_size": 20,
                                                      "multi_probe_level": 0})
        self.vote_distance, self.cluster_m = vote_distance, cluster_m
        self.index_of = {n: i for i, n in enumerate(db.names)}
        self.matcher = cv2.BFMatcher(cv2.NORM_HAMMING)
        self.candidates, self.min_inliers, self.ratio = candidates, min_inliers, ratio
        self.use = use
        c = db.camera
        self.k = np.array([[c["fx"], 0, c["cx"]], [0, c["fy"], c["cy"]], [0, 0, 1]], np.float64)
        self.width = int(c["width"])

    def query(self, image_bgr: np.ndarray, exclude: str | None = None,
              prior: tuple[float, float, float] | None = None,
              shortlist: tuple[float, float, float] | None = None) -> PlaceFix | None:
        """The place of an image; ``exclude`` names a database image to leave out (a survey
        image queried against the others, for calibration and tests); ``prior`` (east m,
        north m, sigma m), an estimate independent of the caller's filter (the edge CNN's),
        weighs the places that the matches support. ``shortlist`` (east m, north m, sigma m;
        the filter's estimate): only survey images within 3 sigma + ``cluster_m`` of it are
        candidates, and at most ``shortlist_candidates`` of them are verified (the loop's frame
        budget); it chooses candidates only and weighs nothing, so the fix stays a measurement
        of its own."""
        if image_bgr.shape[1] != self.width:
            h = round(image_bgr.shape[0] * self.width / image_bgr.shape[1])
            image_bgr = cv2.resize(image_bgr, (self.width, h), interpolation=cv2.INTER_AREA)
        pts, desc = self.extract(image_bgr)
        if len(desc) < 8:
            return None
        skip = self.index_of.get(exclude, -1) if exclude is not None else -1
        idx, dist = self.index.knnSearch(desc, 2 if skip >= 0 else 1, params={"checks": 64})
        idx, dist = idx.astype(np.int64), dist.astype(np.int64)
        if skip >= 0:                       # the nearest descriptor of another image
            own = (idx[:, 0] >= 0) & (self.db.owner[np.maximum(idx[:, 0], 0)] == skip)
            idx[own, 0], dist[own, 0] = idx[own, 1], dist[own, 1]
        ok = (idx[:, 0] >= 0) & (dist[:, 0] < self.vote_distance)
        votes = np.bincount(self.db.owner[idx[ok, 0]], minlength=len(self.db))
        if skip >= 0:
            votes[skip] = 0
        n_cands = self.candidates
        if shortlist is not None:
            d = np.hypot(self.db.poses[:, 0] - shortlist[0], self.db.poses[:, 1] - shortlist[1])
            votes[d > 3.0 * shortlist[2] + self.cluster_m] = 0
            n_cands = min(n_cands, self.shortlist_candidates)
        cands = [int(c) for c in np.argsort(-votes, kind="stable")[:n_cands] if votes[c] > 0]
        matches = []
        for c in cands:
            p_db, d_db = self.db.image(c)
            if len(d_db) < 8:
                continue
            pairs = self.matcher.knnMatch(desc, d_db, k=2)
            good = [m[0] for m in pairs if len(m) == 2 and m[0].distance < self.ratio * m[1].distance]
            if len(good) < self.min_inliers:
                continue
            pq = pts[[g.queryIdx for g in good]].astype(np.float64)
            pd = p_db[[g.trainIdx for g in good]].astype(np.float64)
            yaw, inliers = relative_yaw_deg(pd, pq, self.k)
            if inliers < self.min_inliers:
                continue
            e, n, h = self.db.poses[c]
            matches.append(PlaceMatch(c, inliers, yaw, float(e), float(n), float((h + (yaw or 0.0)) % 360.0)))
        if not matches:
            return None
        matches.sort(key=lambda m: -m.inliers)
        used = self._consensus(matches, prior)
        total = float(sum(m.inliers for m in used))
        w = np.array([m.inliers for m in used], np.float64)
        e = float(np.average([m.east_m for m in used], weights=w))
        n = float(np.average([m.north_m for m in used], weights=w))
        a = np.radians([m.heading_deg for m in used])
        h = float(np.degrees(np.arctan2((w * np.sin(a)).sum(), (w * np.cos(a)).sum())) % 360.0)
        spread = math.sqrt(np.average([(m.east_m - e) ** 2 + (m.north_m - n) ** 2 for m in used], weights=w) / 2)
        # a neighbour is on average a couple of metres away; less support, less certain
        sigma = math.hypot(spread, 2.0 * math.sqrt(30.0 / total))
        dh = [abs((m.heading_deg - h + 180) % 360 - 180) for m in used]
        sigma_h = math.hypot(float(np.average(dh, weights=w)), 3.0 * math.sqrt(30.0 / total))
        return PlaceFix(e, n, h, sigma, sigma_h, used)

    def _consensus(self, matches: list[PlaceMatch], prior) -> list[PlaceMatch]:
        """The verified neighbours that agree: matches within ``cluster_m`` of each other
        form a place, scored by their summed inliers (times the prior's weight, a Cauchy
        kernel of the distance from ``prior`` = (east m, north m, sigma m), when given); the
        best place's ``use`` strongest matches."""
        best, best_score = None, -1.0
        for seed in matches:
            group = [m for m in matches if math.hypot(m.east_m - seed.east_m, m.north_m - seed.north_m) < self.cluster_m]
            score = float(sum(m.inliers for m in group))
            if prior is not None:
                ge = np.average([m.east_m for m in group], weights=[m.inliers for m in group])
                gn = np.average([m.north_m for m in group], weights=[m.inliers for m in group])
                d = math.hypot(ge - prior[0], gn - prior[1])
                score /= 1.0 + (d / (2.0 * prior[2])) ** 2
            if score > best_score:
                best, best_score = group, score
        return best[: self.use]
