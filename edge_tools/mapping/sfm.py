"""Structure from motion for a map: the keyframes reconstructed by COLMAP (pycolmap's incremental
mapper), each model it makes placed on the map's ENU frame by the survey's geotags and compass;
what the robot localizes against afterwards (:mod:`edge.localization.structure`).

Features are the robot's own (OpenCV SIFT, :class:`edge.localization.structure.SiftFeatures`),
written into COLMAP's database, so the descriptors stored with each 3D point are the ones a
query image is matched with at run time (COLMAP's own SIFT differs in detail). Pairs are the
keyframes within ``pair_radius_m`` of each other by their geotags (COLMAP's spatial matcher, the
geotags written as pose priors), so several surveys of one street are matched with each other,
not only in sequence.

Placement (:func:`align_to_geotags`): each model's rotation from its cameras' axes (optical axis
onto the compass heading, image down onto gravity), its scale and shift from its camera centres
onto their geotags. The mapper's own use of the pose priors in its bundle adjustment
(``use_prior_position``) was tried and is off: on a 30 s straight drive it left the cameras 12
degrees (median) off their heading, no better than without it. A model whose placed centres lie
further from their geotags than the geotags' own scatter allows is refused (it bends or stretches
where the drive did not: short forward-looking baselines at 320 x 240 make such models).

Frames: ENU metres of the map's datum, up from the datum's height; the camera is x right, y down,
z forward (OpenCV and COLMAP alike); pixel coordinates continuous (the top-left pixel's centre is
at 0.5, 0.5, as in COLMAP and the simulator's intrinsics).
"""

from __future__ import annotations

import math
import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from edge.localization.structure import SiftFeatures, camera_heading_deg

MIN_TRACK = 3               # observations a 3D point needs to enter the map
MAX_POINT_ERROR_PX = 2.0    # mean reprojection error a 3D point may have
MIN_PLACEMENT_LIMIT_M = 3.0  # a model whose placed centres lie further from their geotags (median; at least
                             # this, else twice their sigma) is refused: it bends or stretches where the drive did not


@dataclass(frozen=True)
class Keyframe:
    name: str
    grey: np.ndarray
    east_m: float            # geotag: the camera's position (smoothed GPS, moved by the lever arm)
    north_m: float
    up_m: float              # the camera's height above the datum
    heading_deg: float       # true, clockwise from north
    sigma_m: float           # the geotag's one-sigma per axis


@dataclass
class Structure:
    xyz: np.ndarray              # (p, 3) ENU metres
    descriptors: np.ndarray      # (p, 128) uint8: each point's descriptor (its observations' medoid)
    track: np.ndarray            # (p,) observations
    seen_by: list[np.ndarray]    # per keyframe: indices of the points it observes
    registered: np.ndarray       # (k,) bool: keyframes the reconstruction placed
    centres: np.ndarray          # (k, 3) the reconstructed camera centres (nan: not registered)
    headings_deg: np.ndarray     # (k,) the reconstructed headings (nan: not registered)
    georeg_residual_m: np.ndarray  # (registered,) horizontal distance, reconstructed centre to geotag
    models: int
    models_refused: int
    mean_reprojection_px: float
    log: list[str]




@dataclass(frozen=True)
class Alignment:
    """A model's similarity onto the map's frame: x_map = scale * rotation @ x_model + shift (m)."""

    rotation: np.ndarray
    scale: float
    shift: np.ndarray

    def apply(self, xyz: np.ndarray) -> np.ndarray:
        return self.scale * (np.asarray(xyz) @ self.rotation.T) + self.shift

    def heading_deg(self, cam_from_world: np.ndarray) -> float:
        """A model camera's heading in the map's frame."""
        return camera_heading_deg(np.asarray(cam_from_world) @ self.rotation.T)


def align_to_geotags(rotations: np.ndarray, centres: np.ndarray, keyframes: list[Keyframe]) -> Alignment:
    """The similarity that puts a model on the map's frame: its rotation from the cameras' axes
    (each camera's optical axis onto its compass heading, level, and its image's down onto
    gravity: Wahba's problem, solved by SVD), then its scale and shift from the camera centres
    onto their geotags (least squares). ``rotations``: (k, 3, 3) cam_from_world of the model;
    ``centres``: (k, 3). A model of a straight drive is placed as well as a winding one: the
    positions alone leave its roll about the street unknown, the cameras' axes do not."""
    heading = np.radians([kf.heading_deg for kf in keyframes])
    fwd_w = np.column_stack([np.sin(heading), np.cos(heading), np.zeros(len(heading))])
    down_w = np.tile([0.0, 0.0, -1.0], (len(heading), 1))
    fwd_m, down_m = rotations[:, 2, :], rotations[:, 1, :]
    h = fwd_m.T @ fwd_w + down_m.T @ down_w                 # sum of m w^T
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ u.T))
    rot = vt.T @ np.diag([1.0, 1.0, d]) @ u.T               # world_from_model
    c = centres @ rot.T
    geo = np.array([[kf.east_m, kf.north_m] for kf in keyframes])
    up = np.array([kf.up_m for kf in keyframes])
    dc, dg = c[:, :2] - c[:, :2].mean(axis=0), geo - geo.mean(axis=0)
    spread = float((dc ** 2).sum())
    scale = float((dc * dg).sum() / spread) if spread > 1e-9 else 1.0
    if not scale > 0:
        scale = 1.0
    shift = np.array([*(geo.mean(axis=0) - scale * c[:, :2].mean(axis=0)), float(up.mean() - scale * c[:, 2].mean())])
    return Alignment(rot, scale, shift)


def pycolmap_version() -> str:
    import pycolmap
    return str(pycolmap.__version__)


def _write_features(db, image_id: int, grey: np.ndarray, sift: SiftFeatures) -> int:
    import pycolmap
    pts, desc, scale, angle = sift.detect(grey)
    kp = np.column_stack([pts[:, 0], pts[:, 1], scale, angle]).astype(np.float32)
    db.write_keypoints(image_id, kp)
    db.write_descriptors(image_id, pycolmap.FeatureDescriptors(pycolmap.FeatureExtractorType.SIFT, desc))
    return len(desc)


def reconstruct(keyframes: list[Keyframe], camera: dict, *, pair_radius_m: float = 12.0, neighbours: int = 12,
                features: int = 1000, seed: int = 0, workdir=None, options: dict | None = None,
                progress=print) -> Structure:
    """The keyframes' structure in the ENU frame; ``camera``: fx, fy, cx, cy, width, height (px);
    ``options``: COLMAP incremental-pipeline options to override (dotted names, e.g.
    ``{"mapper.init_min_tri_angle": 8.0}``)."""
    import pycolmap
    own = workdir is None
    work = Path(tempfile.mkdtemp(prefix="edge-sfm-")) if own else Path(workdir)
    try:
        return _reconstruct(pycolmap, keyframes, camera, pair_radius_m, neighbours, features, seed, work,
                            options or {}, progress)
    finally:
        if own:
            shutil.rmtree(work, ignore_errors=True)


def _reconstruct(pycolmap, keyframes, camera, pair_radius_m, neighbours, features, seed, work, options, progress):
    pycolmap.set_random_seed(seed)
    pycolmap.logging.minloglevel = 1           # COLMAP's warnings and errors only: the progress is ours
    t0 = time.monotonic()
    images = work / "images"
    images.mkdir(parents=True, exist_ok=True)
    for kf in keyframes:
        cv2.imwrite(str(images / f"{kf.name}.png"), kf.grey)
    db_path = work / "database.db"
    db_path.unlink(missing_ok=True)
    pycolmap.Database.open(db_path).close()
    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = "PINHOLE"
    reader.camera_params = ",".join(f"{camera[k]:.6f}" for k in ("fx", "fy", "cx", "cy"))
    pycolmap.import_images(db_path, images, pycolmap.CameraMode.SINGLE, options=reader)
    by_name = {f"{kf.name}.png": kf for kf in keyframes}
    sift = SiftFeatures(features)
    db = pycolmap.Database.open(db_path)
    n_feat = []
    for i, im in enumerate(db.read_all_images()):
        kf = by_name[im.name]
        n_feat.append(_write_features(db, im.image_id, kf.grey, sift))
        s2 = kf.sigma_m ** 2
        db.write_pose_prior(pycolmap.PosePrior(
            corr_data_id=im.data_id, position=np.array([kf.east_m, kf.north_m, kf.up_m]),
            position_covariance=np.diag([s2, s2, 0.05 ** 2]),
            coordinate_system=pycolmap.PosePriorCoordinateSystem.CARTESIAN))
        if progress and (i + 1) % 200 == 0:
            progress(f"  structure: features {i + 1}/{len(keyframes)}")
    db.close()
    progress(f"  structure: {np.mean(n_feat):.0f} features per keyframe ({time.monotonic() - t0:.0f} s); "
             f"matching pairs within {pair_radius_m:g} m...")
    pairing = pycolmap.SpatialPairingOptions()
    pairing.max_distance = pair_radius_m
    pairing.max_num_neighbors = neighbours
    pairing.ignore_z = True
    pycolmap.match_spatial(db_path, pairing_options=pairing, device=pycolmap.Device.cpu)
    opts = pycolmap.IncrementalPipelineOptions()
    opts.random_seed = seed
    opts.use_prior_position = False            # placed afterwards (align_to_geotags): see the module's note
    opts.ba_refine_focal_length = False
    opts.ba_refine_principal_point = False
    opts.ba_refine_extra_params = False
    opts.mapper.abs_pose_refine_focal_length = False
    opts.mapper.abs_pose_refine_extra_params = False
    opts.mapper.init_min_tri_angle = 4.0        # a street drive looks forward: small angles
    opts.mapper.init_min_num_inliers = 50
    opts.mapper.abs_pose_min_num_inliers = 20
    opts.min_model_size = 10
    for name, value in options.items():
        *path, leaf = name.split(".")
        target = opts
        for part in path:
            target = getattr(target, part)
        setattr(target, leaf, value)
    progress(f"  structure: matched ({time.monotonic() - t0:.0f} s); incremental mapping (COLMAP)...")
    models = pycolmap.incremental_mapping(db_path, images, work / "sparse", options=opts)
    progress(f"  structure: mapped ({time.monotonic() - t0:.0f} s)")
    return _export(pycolmap, models, keyframes, db_path, progress)


def _export(pycolmap, models, keyframes, db_path, progress) -> Structure:
    log = []
    index = {f"{kf.name}.png": i for i, kf in enumerate(keyframes)}
    k = len(keyframes)
    centres = np.full((k, 3), np.nan)
    headings = np.full(k, np.nan)
    xyz, desc, track, seen = [], [], [], [[] for _ in range(k)]
    db = pycolmap.Database.open(db_path)
    descriptors = {}
    reproj = []
    refused = 0
    for mi, rec in sorted(models.items()):
        names = [im.name for im in rec.images.values() if im.has_pose]
        if not names:
            continue
        rows = [index[n] for n in names]
        ims = [rec.find_image_with_name(n) for n in names]
        ctr = np.array([im.projection_center() for im in ims])
        rots = np.array([np.asarray(im.cam_from_world().rotation.matrix()) for im in ims])
        fit = align_to_geotags(rots, ctr, [keyframes[i] for i in rows])
        placed = fit.apply(ctr)
        resid = np.hypot(*(placed[:, :2] - np.array([[keyframes[i].east_m, keyframes[i].north_m] for i in rows])).T)
        line = (f"  model {mi}: {len(names)} keyframes, {rec.num_points3D()} points, reprojection "
                f"{rec.compute_mean_reprojection_error():.2f} px; placed on the geotags and compass: scale "
                f"{fit.scale:.3f}, centres {np.median(resid):.2f} m from their geotags (median)")
        limit = max(MIN_PLACEMENT_LIMIT_M, 2.0 * float(np.median([keyframes[i].sigma_m for i in rows])))
        bent = np.median(resid) > limit          # the model bends or stretches where the drive did not
        line += f": refused (limit {limit:.1f} m)" if bent else f" (limit {limit:.1f} m)"
        progress(line)
        log.append(line.strip())
        if bent:
            refused += 1
            continue
        reproj.append(rec.compute_mean_reprojection_error())
        centres[rows] = placed
        headings[rows] = [fit.heading_deg(r) for r in rots]
        kf_of = {iid: index[im.name] for iid, im in rec.images.items()}
        for iid in kf_of:
            if iid not in descriptors:
                descriptors[iid] = np.asarray(db.read_descriptors(iid).data)
        for p in rec.points3D.values():
            els = [(el.image_id, el.point2D_idx) for el in p.track.elements]
            if len(els) < MIN_TRACK or p.error > MAX_POINT_ERROR_PX:
                continue
            ds = np.array([descriptors[iid][idx] for iid, idx in els], np.float32)
            medoid = ds[np.argmin(((ds[:, None, :] - ds[None, :, :]) ** 2).sum(-1).sum(1))]
            j = len(xyz)
            xyz.append(fit.apply(np.asarray(p.xyz)[None])[0])
            desc.append(medoid.astype(np.uint8))
            track.append(len(els))
            for iid, _ in els:
                seen[kf_of[iid]].append(j)
    db.close()
    reg = ~np.isnan(centres[:, 0])
    geo = np.array([[kf.east_m, kf.north_m] for kf in keyframes])
    resid = np.hypot(*(centres[reg, :2] - geo[reg]).T) if reg.any() else np.zeros(0)   # kept models only
    return Structure(np.asarray(xyz, np.float64).reshape(-1, 3), np.asarray(desc, np.uint8).reshape(-1, 128),
                     np.asarray(track, np.int32),
                     [np.unique(np.asarray(s, np.int32)) for s in seen], reg, centres, headings, resid, len(models), refused,
                     float(np.mean(reproj)) if reproj else math.nan, log)
