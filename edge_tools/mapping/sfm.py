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
import os
import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from edge.angles import wrap_180
from edge.localization.structure import SiftFeatures, camera_heading_deg, distortion_terms

from .tie import PlacedModel, find_links, placement_sigma_m, solve_shifts

MIN_TRACK = 3               # observations a 3D point needs to enter the map
MAX_POINT_ERROR_PX = 2.0    # mean reprojection error a 3D point may have
MIN_TRIANGULATION_DEG = 0.5  # the angle between a new 3D point's rays COLMAP needs (its default: 1.5)
MIN_KEPT_KEYFRAMES = 10     # a model left with fewer keyframes placed consistently is refused
HEADING_RESIDUAL_DEG = 3.0  # a keyframe whose placed heading is further than this (or 3 robust sigma of the
                            # model's) from its compass heading is where the model bends: left out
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
    session: int = 0         # which survey drive (the bias of different drives is independent)
    t_s: float = 0.0         # when, in that drive (s)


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
    placement_sigma_m: np.ndarray = None  # (k,) each keyframe's model placement one-sigma per axis after tying (nan: not registered)
    links: list = None                    # the ties between models (:class:`.tie.Link`)
    shifts_m: np.ndarray = None           # (kept models, 2) east, north: how far the ties moved each
    keyframe_model: np.ndarray = None     # (k,) which kept model placed each keyframe (-1: none)
    camera: dict = None                   # the camera the points were reconstructed with (refined: --refine-intrinsics)
    refinement: dict = None               # where the camera was refined: what the survey fixed it to, or why not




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


def align_to_geotags(rotations: np.ndarray, centres: np.ndarray, keyframes: list[Keyframe],
                     points: np.ndarray | None = None) -> Alignment:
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
    if points is not None and len(points):
        ground = scale_from_ground(c, points @ rot.T, np.array([kf.up_m for kf in keyframes]), scale)
        if ground is not None:
            scale = ground
    shift = np.array([*(geo.mean(axis=0) - scale * c[:, :2].mean(axis=0)), float(up.mean() - scale * c[:, 2].mean())])
    return Alignment(rot, scale, shift)


def scale_from_ground(centres: np.ndarray, points: np.ndarray, heights_m: np.ndarray, scale0: float,
                      min_points: int = 50) -> float | None:
    """A model's scale from its cameras' height above the ground it sees: ``centres`` and
    ``points`` in the model's units, already turned level (z up); ``heights_m``: each camera's
    height above the ground (m); ``scale0``: a first scale (from the geotags) to find the ground
    by. The ground points are those within 6 m (horizontally) of a camera and about its height
    below it; their median drop, in model units, against the cameras' height in metres is the
    scale. None where fewer than ``min_points`` ground points are seen. Over a short single-pass
    model the geotags' wandering bias makes a scale several per cent off; the ground does not."""
    from scipy.spatial import cKDTree

    d, j = cKDTree(centres[:, :2]).query(points[:, :2])
    drop = centres[j, 2] - points[:, 2]                       # model units below the nearest camera
    h = heights_m[j]
    scale = scale0
    for _ in range(3):
        ground = (d * scale < 6.0) & (np.abs(drop * scale - h) < 0.25 * h)
        if ground.sum() < min_points:
            return None
        scale = float(np.median(h[ground] / drop[ground]))
    return scale if scale > 0 else None


def heading_residuals_deg(fit: Alignment, rotations: np.ndarray, keyframes: list[Keyframe]) -> np.ndarray:
    """Each camera's placed heading minus its keyframe's compass heading (deg, in [-180, 180))."""
    return np.array([wrap_180(fit.heading_deg(r) - kf.heading_deg) for r, kf in zip(rotations, keyframes, strict=True)])


def _place_straight_part(rotations, centres, keyframes, points=None) -> tuple[Alignment, np.ndarray, float]:
    """The placement of a model that may bend: fitted once, then again on the keyframes whose
    headings agree with the majority's, so a bent tail (COLMAP's models of a street can curl
    at a turn) neither rotates the rest nor stays in the map. Returns the alignment, which
    keyframes it keeps and the heading limit used (deg)."""
    fit = align_to_geotags(rotations, centres, keyframes, points)
    res = heading_residuals_deg(fit, rotations, keyframes)
    med = float(np.median(res))
    limit = max(HEADING_RESIDUAL_DEG, 3.0 * 1.4826 * float(np.median(np.abs(res - med))))
    core = np.abs(wrap_180(res - med)) <= limit
    if core.all() and abs(med) <= limit:
        return fit, core, limit
    if core.sum() >= MIN_KEPT_KEYFRAMES:
        fit = align_to_geotags(rotations[core], centres[core], [kf for kf, c in zip(keyframes, core, strict=True) if c],
                               points)
        res = heading_residuals_deg(fit, rotations, keyframes)
    return fit, np.abs(res) <= limit, limit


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
                bias_sigma_m: float = 3.5, bias_tau_s: float = 60.0, threads: int = -1,
                refine_intrinsics: bool = False, progress=print) -> Structure:
    """The keyframes' structure in the ENU frame; ``camera``: fx, fy, cx, cy, width, height (px);
    ``options``: COLMAP incremental-pipeline options to override (dotted names, e.g.
    ``{"mapper.init_min_tri_angle": 8.0}``); ``bias_sigma_m``, ``bias_tau_s``: the survey
    receiver's slow bias (per axis, first-order Gauss-Markov), which weighs the models when they
    are tied to each other (:mod:`.tie`); ``threads``: COLMAP's matching and mapping threads (-1: every
    core; 1: the same keyframes and seed give the same structure, bit for bit, where threads do not);
    ``refine_intrinsics``: for a camera never calibrated, the reconstruction refines its focal
    length and two radial terms (:func:`refined_camera`: the camera of its model of the most
    keyframes); the models whose own refinement found that camera are the structure, the others
    are left out (said in ``refinement``'s note), and where no camera was found the structure is
    made with the given one. The structure's ``camera`` says which was used."""
    import pycolmap
    own = workdir is None
    work = Path(tempfile.mkdtemp(prefix="edge-sfm-")) if own else Path(workdir)
    args = (pair_radius_m, neighbours, features, seed, threads, options or {})
    try:
        refinement, models, db = None, None, work / "structure" / "database.db"
        if refine_intrinsics:
            progress("  structure: refining the camera from the survey (focal length, two radial terms)...")
            found = _map(pycolmap, keyframes, camera, *args, work / "refine", progress, refine=True)
            refined, refinement = refined_camera(found, camera)
            if refined is not None:
                # the self-calibrating models themselves: held at the refined camera from the start, the same
                # keyframes fall into a bent model on the real clip (reprojection 1.0 px against 0.6)
                models = {mi: rec for mi, rec in found.items() if _same_camera(rec, refined)}
                if len(models) < len(found):
                    refinement["note"] += (f"; {len(found) - len(models)} smaller model(s) left out: their camera "
                                           f"refined to another focal length or distortion")
                camera, db = refined, work / "refine" / "database.db"
            progress(f"  structure: {refinement['note']}")
        if models is None:
            models = _map(pycolmap, keyframes, camera, *args, work / "structure", progress)
        st = _export(pycolmap, models, keyframes, db, camera, (bias_sigma_m, bias_tau_s), progress)
        st.camera, st.refinement = dict(camera), refinement
        return st
    finally:
        if own:
            shutil.rmtree(work, ignore_errors=True)


REFINE_MIN_IMAGES = 10          # a refined camera is taken from a model of at least this many keyframes
REFINE_FOCAL_RANGE = (0.5, 2.0)  # of the given focal length: beyond it the survey did not fix the camera
REFINE_MAX_RADIAL = 1.0          # |k1|, |k2| beyond this: the same


REFINE_SAME_FOCAL = 0.03        # a model's own refined focal length within this fraction of the map's: the same camera
REFINE_SAME_RADIAL = 0.03       # and its k1, k2 within this


def _radial(rec) -> tuple[float, float, float, float, float]:
    """A self-calibrating model's camera (COLMAP's RADIAL): focal length, cx, cy (px), k1, k2."""
    f, cx, cy, k1, k2 = (float(v) for v in next(iter(rec.cameras.values())).params)
    return f, cx, cy, k1, k2


def _same_camera(rec, camera: dict) -> bool:
    f, _, _, k1, k2 = _radial(rec)
    d = camera["distortion"]
    return abs(f / camera["fx"] - 1.0) <= REFINE_SAME_FOCAL and abs(k1 - d[0]) <= REFINE_SAME_RADIAL \
        and abs(k2 - d[1]) <= REFINE_SAME_RADIAL


def colmap_camera(camera: dict) -> tuple[str, str]:
    """COLMAP's camera model and parameters for ``camera`` (fx, fy, cx, cy and OpenCV's
    distortion k1, k2, p1, p2, k3): PINHOLE where it states no distortion, else FULL_OPENCV
    (the same model, its rational terms k4-k6 zero)."""
    d = distortion_terms(camera)
    head = [camera[k] for k in ("fx", "fy", "cx", "cy")]
    if not any(d):
        return "PINHOLE", ",".join(f"{v:.6f}" for v in head)
    return "FULL_OPENCV", ",".join(f"{v:.9g}" for v in [*head, *d, 0.0, 0.0, 0.0])


def refined_camera(models: dict, camera: dict) -> tuple[dict | None, dict]:
    """The camera a self-calibrating reconstruction (COLMAP's RADIAL model: one focal length,
    the principal point held, k1 and k2) found, from its model of the most keyframes, as an
    OpenCV camera dict (distortion k1, k2, 0, 0, 0); None (and why, in the returned note) where
    no model holds ``REFINE_MIN_IMAGES`` keyframes or the values are beyond what a survey fixes."""
    best = max(models.values(), key=lambda rec: rec.num_reg_images(), default=None)
    if best is None or best.num_reg_images() < REFINE_MIN_IMAGES:
        n = 0 if best is None else best.num_reg_images()
        return None, {"refined": False, "note": f"the camera was not refined: the largest model holds {n} keyframes "
                                                 f"(at least {REFINE_MIN_IMAGES} needed); the given camera is kept"}
    f, cx, cy, k1, k2 = _radial(best)
    f0 = 0.5 * (camera["fx"] + camera["fy"])
    if not (REFINE_FOCAL_RANGE[0] <= f / f0 <= REFINE_FOCAL_RANGE[1] and abs(k1) <= REFINE_MAX_RADIAL
            and abs(k2) <= REFINE_MAX_RADIAL):
        return None, {"refined": False, "note": f"the camera was not refined: the survey gave focal {f:.1f} px "
                                                 f"(given {f0:.1f}), k1 {k1:.3f}, k2 {k2:.3f}, beyond what it fixes; "
                                                 "the given camera is kept (calibrate it: edge calibrate camera)"}
    out = {**camera, "fx": f, "fy": f, "cx": cx, "cy": cy, "distortion": [k1, k2, 0.0, 0.0, 0.0]}
    hfov = math.degrees(2.0 * math.atan(camera["width"] / (2.0 * f)))
    return out, {"refined": True, "fx_px": f, "given_fx_px": f0, "k1": k1, "k2": k2, "hfov_deg": hfov,
                 "keyframes": best.num_reg_images(),
                 "note": f"camera refined on {best.num_reg_images()} keyframes: focal {f:.1f} px (given {f0:.1f}; "
                         f"{hfov:.1f} deg across), k1 {k1:.3f}, k2 {k2:.3f}"}


def _map(pycolmap, keyframes, camera, pair_radius_m, neighbours, features, seed, threads, options, work, progress,
         refine: bool = False) -> dict:
    """COLMAP's models of the keyframes (its database and models under ``work``); ``refine``: the
    camera is COLMAP's RADIAL model started from ``camera`` and refined in every bundle
    adjustment (else held as given)."""
    pycolmap.set_random_seed(seed)
    # COLMAP's errors only: its warnings (a bundle adjustment's failed Cholesky step, a model discarded as too
    # small) are its search at work, not the user's to act on, and the progress lines are ours;
    # EDGE_COLMAP_LOG=1 shows them
    pycolmap.logging.minloglevel = 1 if os.environ.get("EDGE_COLMAP_LOG") == "1" else 2
    t0 = time.monotonic()
    images = work / "images"
    images.mkdir(parents=True, exist_ok=True)
    for kf in keyframes:
        cv2.imwrite(str(images / f"{kf.name}.png"), kf.grey)
    db_path = work / "database.db"
    db_path.unlink(missing_ok=True)
    pycolmap.Database.open(db_path).close()
    reader = pycolmap.ImageReaderOptions()
    if refine:
        d = (list(camera.get("distortion") or []) + [0.0] * 2)[:2]
        reader.camera_model = "RADIAL"
        reader.camera_params = ",".join(f"{v:.9g}" for v in (0.5 * (camera["fx"] + camera["fy"]), camera["cx"],
                                                             camera["cy"], *d))
    else:
        reader.camera_model, reader.camera_params = colmap_camera(camera)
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
    matching = pycolmap.FeatureMatchingOptions()
    matching.num_threads = threads
    pycolmap.match_spatial(db_path, matching_options=matching, pairing_options=pairing, device=pycolmap.Device.cpu)
    opts = pycolmap.IncrementalPipelineOptions()
    opts.random_seed = seed
    opts.num_threads = threads
    opts.use_prior_position = False            # placed afterwards (align_to_geotags): see the module's note
    opts.ba_refine_focal_length = refine
    opts.ba_refine_principal_point = False
    opts.ba_refine_extra_params = refine
    opts.mapper.abs_pose_refine_focal_length = refine
    opts.mapper.abs_pose_refine_extra_params = refine
    opts.mapper.init_min_tri_angle = 4.0        # a street drive looks forward: small angles
    # a point seen along the drive's own axis has a small angle between its rays: COLMAP's 1.5 degree
    # minimum kept 60-110 points a keyframe on the simulated street, and the robot's matches fell
    # short of a fix where the map was thin (docs/maps.md); 0.5 degrees keeps more of them
    opts.mapper.filter_min_tri_angle = MIN_TRIANGULATION_DEG
    opts.triangulation.min_angle = MIN_TRIANGULATION_DEG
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
    return models


def _export(pycolmap, models, keyframes, db_path, camera, bias, progress) -> Structure:
    log = []
    index = {f"{kf.name}.png": i for i, kf in enumerate(keyframes)}
    k = len(keyframes)
    db = pycolmap.Database.open(db_path)
    descriptors = {}
    reproj = []
    refused = 0
    placed_models: list[PlacedModel] = []
    for mi, rec in sorted(models.items()):
        names = [im.name for im in rec.images.values() if im.has_pose]
        if not names:
            continue
        rows = [index[n] for n in names]
        ims = [rec.find_image_with_name(n) for n in names]
        ctr = np.array([im.projection_center() for im in ims])
        rots = np.array([np.asarray(im.cam_from_world().rotation.matrix()) for im in ims])
        good = np.array([p.xyz for p in rec.points3D.values()
                         if p.track.length() >= MIN_TRACK and p.error <= MAX_POINT_ERROR_PX]).reshape(-1, 3)
        fit, keep, turn = _place_straight_part(rots, ctr, [keyframes[i] for i in rows], good)
        dropped = int((~keep).sum())
        rows, ctr, rots = [r for r, k_ in zip(rows, keep, strict=True) if k_], ctr[keep], rots[keep]
        placed = fit.apply(ctr)
        geo = np.array([[keyframes[i].east_m, keyframes[i].north_m] for i in rows]).reshape(-1, 2)
        resid = np.hypot(*(placed[:, :2] - geo).T) if len(rows) else np.full(1, np.inf)
        line = (f"  model {mi}: {len(names)} keyframes, {rec.num_points3D()} points, reprojection "
                f"{rec.compute_mean_reprojection_error():.2f} px; placed on the geotags and compass: scale "
                f"{fit.scale:.3f}, centres {np.median(resid):.2f} m from their geotags (median)")
        if dropped:
            line += f"; {dropped} keyframes whose heading disagrees by more than {turn:.1f} deg left out (a bend)"
        limit = max(MIN_PLACEMENT_LIMIT_M, 2.0 * float(np.median([keyframes[i].sigma_m for i in rows] or [0.0])))
        bent = np.median(resid) > limit or len(rows) < MIN_KEPT_KEYFRAMES   # bends or stretches where the drive did not
        line += f": refused (limit {limit:.1f} m)" if bent else f" (limit {limit:.1f} m)"
        progress(line)
        log.append(line.strip())
        if bent:
            refused += 1
            continue
        reproj.append(rec.compute_mean_reprojection_error())
        local = {r: j for j, r in enumerate(rows)}
        seen = [[] for _ in rows]
        kf_of = {iid: index[im.name] for iid, im in rec.images.items()}
        for iid in kf_of:
            if iid not in descriptors:
                descriptors[iid] = np.asarray(db.read_descriptors(iid).data)
        xyz, desc, track = [], [], []
        for p in rec.points3D.values():
            # observations by the keyframes kept (a bent tail's are not)
            els = [(el.image_id, el.point2D_idx) for el in p.track.elements if kf_of[el.image_id] in local]
            if len(els) < MIN_TRACK or p.error > MAX_POINT_ERROR_PX:
                continue
            ds = np.array([descriptors[iid][idx] for iid, idx in els], np.float32)
            medoid = ds[np.argmin(((ds[:, None, :] - ds[None, :, :]) ** 2).sum(-1).sum(1))]
            for iid, _ in els:
                seen[local[kf_of[iid]]].append(len(xyz))
            xyz.append(fit.apply(np.asarray(p.xyz)[None])[0])
            desc.append(medoid.astype(np.uint8))
            track.append(len(els))
        sessions = np.array([keyframes[i].session for i in rows])
        times = np.array([keyframes[i].t_s for i in rows])
        placed_models.append(PlacedModel(
            np.asarray(rows), placed, np.array([fit.heading_deg(r) for r in rots]),
            np.asarray(xyz, np.float64).reshape(-1, 3), np.asarray(desc, np.uint8).reshape(-1, 128),
            np.asarray(track, np.int32), [np.unique(np.asarray(x, np.int64)) for x in seen],
            placement_sigma_m(sessions, times, *bias)))
    db.close()
    shifts = np.zeros((len(placed_models), 2))
    posterior = np.array([m.sigma_m for m in placed_models])
    links = find_links(placed_models, [kf.grey for kf in keyframes], camera, progress=progress)
    if links:
        shifts, posterior = solve_shifts(posterior, links)
        placed_models = [m.shifted(*d) for m, d in zip(placed_models, shifts, strict=True)]
    moved = np.hypot(*shifts.T) if len(shifts) else np.zeros(0)
    line = (f"  tied: {len(links)} links between {len({ln.a for ln in links} | {ln.b for ln in links})} of "
            f"{len(placed_models)} models; shifts median {np.median(moved) if len(moved) else 0:.2f} m, "
            f"max {moved.max() if len(moved) else 0:.2f} m")
    progress(line)                             # the report's structure.ties says it too
    centres = np.full((k, 3), np.nan)
    headings = np.full(k, np.nan)
    sigma = np.full(k, np.nan)
    model_of = np.full(k, -1, np.int32)
    xyz, desc, track, seen = [], [], [], [[] for _ in range(k)]
    base = 0
    for i, (md, s) in enumerate(zip(placed_models, posterior, strict=True)):
        centres[md.rows] = md.centres
        headings[md.rows] = md.headings_deg
        sigma[md.rows] = s
        model_of[md.rows] = i
        for r, pts in zip(md.rows, md.seen, strict=True):
            seen[r].extend((pts + base).tolist())
        xyz.append(md.xyz)
        desc.append(md.descriptors)
        track.append(md.track)
        base += len(md.xyz)
    reg = ~np.isnan(centres[:, 0])
    geo = np.array([[kf.east_m, kf.north_m] for kf in keyframes])
    resid = np.hypot(*(centres[reg, :2] - geo[reg]).T) if reg.any() else np.zeros(0)   # kept models only
    return Structure(np.concatenate(xyz) if xyz else np.zeros((0, 3)),
                     np.concatenate(desc) if desc else np.zeros((0, 128), np.uint8),
                     np.concatenate(track) if track else np.zeros(0, np.int32),
                     [np.unique(np.asarray(x, np.int32)) for x in seen], reg, centres, headings, resid, len(models),
                     refused, float(np.mean(reproj)) if reproj else math.nan, log, sigma, links, shifts, model_of)
