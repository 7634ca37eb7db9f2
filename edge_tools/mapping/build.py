"""``edge map build``: survey sessions to a map folder.

Steps (each with progress): read each session (GPS, compass, frames, intrinsics); smooth its
trajectory over the whole drive (:mod:`.survey`); pick keyframes every ``spacing_m`` of travel or
``turn_deg`` of turning (sharp frames only: the variance of the Laplacian); build the place
database from them (ORB, :class:`edge.localization.place.PlaceDatabase`); detect landmarks in
them and triangulate (:mod:`.landmarks`); the footprint is the keyframes' positions with
``radius_m``. The map's datum is the first session's first good fix unless given.

Structure (``structure=True``, the default; needs the mapping extra, pycolmap): the keyframes are
reconstructed by COLMAP with their geotags as pose priors (:mod:`.sfm`), and the 3D points with the
robot's own SIFT descriptors become ``structure.npz``, what ``structure`` localizes against (2D-3D
matches, PnP). The georegistration is still the survey GPS's: a consumer receiver's slow bias,
averaged over the drives, stays in the map (``stats.georegistration_sigma_m``).
"""

from __future__ import annotations

import datetime as dt
import json
import math
import platform
import subprocess
import time
from pathlib import Path

import cv2
import numpy as np

from edge.angles import wrap_180
from edge.detection.runtime import Detector
from edge.geodesy import Datum
from edge.intrinsics import CameraIntrinsics
from edge.localization.place import PlaceDatabase
from edge.localization.suite import find_suite
from edge.map.folder import MapFolder, write_manifest
from edge.map.footprint import DEFAULT_RADIUS_M, Footprint

from edge.localization.structure import StructureMap

from .landmarks import Ray, triangulate
from .report import reprojection_text
from .sfm import Keyframe, pycolmap_version, reconstruct
from .survey import SURVEY_BIAS_TAU_S, Survey, Trajectory, read_survey, smooth

SHARP_MIN = 15.0                 # variance of the Laplacian below this: a blurred frame, no keyframe
REFINE_CALIBRATED = ("--refine-intrinsics is for a camera never calibrated, and these intrinsics state a distortion "
                     "(a calibration): build without it")
DEFAULT_CAMERA_HEIGHT_M = 1.25   # where neither --camera-height-m nor the session states it


def select_keyframes(s: Survey, tr: Trajectory, spacing_m: float, turn_deg: float) -> list[int]:
    """Indices of ``s.frames``: a frame once the drive has moved ``spacing_m`` or turned
    ``turn_deg`` since the last keyframe, inside the smoothed track's time span, and sharp."""
    chosen, last = [], None
    for i, (t, jpeg) in enumerate(s.frames):
        if t < tr.t[0] or t > tr.t[-1]:
            continue
        e, n, h = (float(v) for v in tr.at(t))
        if last is not None and math.hypot(e - last[0], n - last[1]) < spacing_m and \
                abs(wrap_180(h - last[2])) < turn_deg:
            continue
        grey = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_GRAYSCALE)
        if grey is None or cv2.Laplacian(grey, cv2.CV_64F).var() < SHARP_MIN:
            continue
        chosen.append(i)
        last = (e, n, h)
    return chosen


def _ties(st) -> dict:
    """The report's account of how the models were tied to each other (:mod:`.tie`)."""
    moved = np.hypot(*st.shifts_m.T) if st.shifts_m is not None and len(st.shifts_m) else np.zeros(0)
    sig = st.placement_sigma_m[np.isfinite(st.placement_sigma_m)] if st.placement_sigma_m is not None else np.zeros(0)
    return {"links": len(st.links or []), "models_tied": len({x for ln in st.links or [] for x in (ln.a, ln.b)}),
            "shift_m": {"median": float(np.median(moved)) if len(moved) else 0.0,
                        "max": float(moved.max()) if len(moved) else 0.0},
            "placement_sigma_m": {"median": float(np.median(sig)) if len(sig) else None,
                                  "p95": float(np.percentile(sig, 95)) if len(sig) else None},
            "note": "keyframes of each model localized against the others' points; shifts by least squares "
                    "against each model's placement sigma (the survey bias it keeps)"}


def passes_per_place(en: np.ndarray, session: list[int], radius_m: float = 10.0) -> float:
    """The median, over keyframes, of how many survey sessions have a keyframe within ``radius_m``
    of it (1: each place driven once)."""
    session = np.asarray(session)
    counts = []
    for p in en:
        near = np.hypot(en[:, 0] - p[0], en[:, 1] - p[1]) <= radius_m
        counts.append(len(np.unique(session[near])))
    return float(np.median(counts)) if counts else 1.0


def _git_commit() -> str | None:
    try:
        r = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                           cwd=Path(__file__).resolve().parent, timeout=5)
        return r.stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        return None


def build_map(sessions, out, models_dir="models", *, intrinsics: CameraIntrinsics | None = None,
              declination_deg: float | None = None, datum: Datum | None = None, spacing_m: float = 1.0,
              turn_deg: float = 10.0, radius_m: float = DEFAULT_RADIUS_M, camera_height_m: float | None = None,
              features: int = 400, name: str | None = None, command: str = "", structure: bool = True,
              seed: int = 0, threads: int = -1, refine_intrinsics: bool = False, progress=print) -> dict:
    started = time.monotonic()
    if refine_intrinsics and not structure:
        raise ValueError("--refine-intrinsics refines the camera in the structure from motion: not with --no-structure")
    if refine_intrinsics and intrinsics is not None and any(intrinsics.distortion):
        raise ValueError(REFINE_CALIBRATED)
    if structure:
        try:
            import pycolmap  # noqa: F401
        except ImportError:
            raise ValueError("structure from motion needs pycolmap: pip install 'edge[mapping]' "
                             "(or build without it: --no-structure)") from None
    out = Path(out)
    if out.exists() and any(out.iterdir()):
        raise ValueError(f"{out}: exists and is not empty (a map is written to a new folder)")
    if not sessions:
        raise ValueError("give at least one survey session")
    if not (spacing_m > 0 and radius_m > 0 and turn_deg > 0):
        raise ValueError("--spacing-m, --radius-m and --turn-deg must be positive")
    suite = json.loads(find_suite(models_dir).read_text())
    detector = Detector(Path(models_dir) / suite["models"]["detector"].format(precision="int8"))
    threshold = float(suite.get("score_threshold", 0.5))
    surveys, trajectories, keyframes = [], [], []
    for path in sessions:
        progress(f"reading {path}...")
        s = read_survey(path, datum, intrinsics, declination_deg)
        datum = datum or s.datum
        tr = smooth(s)
        ks = select_keyframes(s, tr, spacing_m, turn_deg)
        progress(f"  {len(s.gps_t)} GPS fixes ({int((~tr.inlier).sum())} refused as outliers), "
                 f"{len(s.frames)} frames -> {len(ks)} keyframes")
        if tr.compass_bias_applied:
            progress(f"  the compass reads {-tr.compass_bias_deg:+.1f} deg off the GPS track's course (which this "
                     f"drive fixes to {tr.course_sigma_deg:.1f} deg): a miscalibrated compass; the keyframes' headings "
                     f"are corrected by it (calibrate the compass: edge calibrate compass)")
        surveys.append(s)
        trajectories.append(tr)
        keyframes.append(ks)
    # each drive's camera height above the ground: the one given, else the session's, else 1.25 m
    heights = [camera_height_m or s.camera_height_m or DEFAULT_CAMERA_HEIGHT_M for s in surveys]
    cams = {(s.camera.width, s.camera.height, round(s.camera.fx, 3)) for s in surveys}
    if len(cams) > 1:
        raise ValueError(f"the sessions' cameras differ ({sorted(cams)}): map one camera at a time")
    cam = surveys[0].camera
    if refine_intrinsics and any(cam.distortion):
        raise ValueError(REFINE_CALIBRATED)
    calibrated = "rms_px" in cam.meta or cam.meta.get("source") == "session calibration" or any(cam.distortion)
    if not (calibrated or refine_intrinsics):
        progress("  the intrinsics state no calibration (no rms_px: nominal?); for a camera never calibrated, "
                 "--refine-intrinsics refines them from the survey (docs/maps.md)")
    images, poses, names, rays = [], [], [], []
    drive, when = [], []                  # each keyframe's survey (index) and time in it (s)
    n_total = sum(len(k) for k in keyframes)
    done = 0
    for si, (s, tr, ks) in enumerate(zip(surveys, trajectories, keyframes, strict=True)):
        for i in ks:
            t, jpeg = s.frames[i]
            bgr = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
            e, n, h = (float(v) for v in tr.at(t))
            e, n = s.arm.camera_from_robot(e, n, h)       # the keyframe is the camera's pose
            k = len(poses)
            poses.append((e, n, h))
            names.append(f"s{si}-{t:08.2f}")
            drive.append(si)
            when.append(float(t))
            images.append((names[-1], cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)))
            det = detector.detect(bgr)
            scale = bgr.shape[1] / cam.width
            for box, label, score in zip(det.boxes, det.labels, det.scores):
                if score < threshold:
                    continue
                x0, y0, x1, y1 = (float(v) / scale for v in box)
                u = 0.5 * (x0 + x1)
                rays.append(Ray(det.classes[int(label) - 1], k, e, n,
                                (h + math.degrees(math.atan2(u - cam.cx, cam.fx))) % 360.0,
                                x1 - x0, y1 - y0, 0.5 * (y0 + y1), cam.fx, cam.fy, cam.cy))
            done += 1
            if done % 100 == 0 or done == n_total:
                progress(f"  keyframes: {done}/{n_total} (detector and features)")
    if len(poses) < 2:
        raise ValueError(f"{len(poses)} keyframe(s): the survey did not move (a map needs a drive)")
    progress("place database...")
    cam_dict = {"fx": cam.fx, "fy": cam.fy, "cx": cam.cx, "cy": cam.cy, "width": cam.width, "height": cam.height}
    db = PlaceDatabase.build(images, np.array(poses), cam_dict, features)
    sfm_stats, sfm_files = None, {}
    if structure:
        progress(f"structure from motion over {len(poses)} keyframes (COLMAP)...")
        stated = float(np.median(np.concatenate([s.gps_sigma_m for s in surveys])))
        kfs = [Keyframe(nm, g, e, n, heights[si], h, max(stated / 2.0, 0.05), si, t)
               for (nm, g), (e, n, h), si, t in zip(images, poses, drive, when, strict=True)]
        # the survey receiver's bias: its stated sigma, the default receiver's time constant
        st = reconstruct(kfs, {**cam_dict, "distortion": list(cam.distortion)}, seed=seed, bias_sigma_m=stated,
                         bias_tau_s=SURVEY_BIAS_TAU_S, threads=threads, refine_intrinsics=refine_intrinsics,
                         progress=progress)
        # the camera the points were made with, where it is not a pinhole at the map's intrinsics
        own = (st.refinement is not None and st.refinement["refined"]) or any(cam.distortion)
        smap = StructureMap.from_lists(st.xyz, st.descriptors, st.seen_by, st.centres[:, 2], st.placement_sigma_m,
                                       st.keyframe_model, st.camera if own else None)
        out.mkdir(parents=True, exist_ok=True)
        if len(smap):
            smap.save(out / "structure.npz")
            sfm_files = {"structure": "structure.npz"}
        else:                                   # every model refused: the map localizes without structure
            progress("  structure: no model placed consistently with its geotags; the map holds no structure")
        r = st.georeg_residual_m
        sfm_stats = {"engine": f"COLMAP (pycolmap {pycolmap_version()}), incremental; each model placed on the geotags and compass",
                     "keyframes_registered": int(st.registered.sum()), "models": st.models,
                     "models_refused": st.models_refused,
                     "points": len(smap), "mean_track": float(st.track.mean()) if len(st.track) else 0.0,
                     # None where no model was kept (JSON has no NaN)
                     "reprojection_error_px": None if math.isnan(st.mean_reprojection_px) else st.mean_reprojection_px,
                     "points_per_keyframe": float(np.mean([len(x) for x in st.seen_by])) if st.seen_by else 0.0,
                     "centre_to_geotag_m": {"mean": float(r.mean()) if len(r) else None,
                                            "p95": float(np.percentile(r, 95)) if len(r) else None},
                     "ties": _ties(st),
                     "log": st.log}
        if st.refinement is not None:
            sfm_stats["camera_refinement"] = st.refinement
        progress(f"  structure: {len(smap)} points, {int(st.registered.sum())} of {len(poses)} keyframes in "
                 f"{st.models} model(s), reprojection {reprojection_text(st.mean_reprojection_px)}")
    progress(f"triangulating {len(rays)} detections...")
    landmarks, lm_stats = triangulate(rays, float(np.median(heights)))
    footprint = Footprint(np.array(poses)[:, :2], radius_m)
    out.mkdir(parents=True, exist_ok=True)
    db.save(out / "place-db.npz")
    classes = list(detector.classes)
    (out / "landmarks.json").write_text(json.dumps({
        "datum": datum.__dict__, "frame": "ENU metres from the datum; facing_deg: bearing the face looks toward, "
        "degrees clockwise from true north (null: a ground marking)", "classes": classes,
        "source": "triangulated from the detector's boxes across keyframes (edge map build)",
        "landmarks": landmarks}, indent=1) + "\n")
    (out / "footprint.json").write_text(json.dumps(footprint.to_json()) + "\n")
    extra = {"centres": st.centres, "reconstructed_heading_deg": st.headings_deg} if structure else {}
    np.savez_compressed(out / "keyframes.npz", poses=np.array(poses), names=np.array(names),
                        points=np.diff(db.starts), **extra)
    georeg = np.concatenate([tr.residual_m[tr.inlier] for tr in trajectories])
    # the map's own error: the survey receiver's slow bias (the stated sigma per axis). A place is geotagged by the passes that
    # saw it, each at one moment: its bias then, not the drive's average (a single pass keeps the
    # whole sigma; this was sigma * sqrt(2 tau / T) before, which a one-survey map's 5.3 m
    # keyframe error showed too small). Independent passes average: sigma / sqrt(passes)
    stated = float(np.median(np.concatenate([s.gps_sigma_m for s in surveys])))
    passes = passes_per_place(np.array(poses)[:, :2], drive)
    map_sigma = stated / math.sqrt(passes)
    stats = {
        "sessions": len(sessions), "keyframes": len(poses),
        "gps_fixes": int(sum(len(s.gps_t) for s in surveys)),
        "gps_refused": int(sum((~tr.inlier).sum() for tr in trajectories)),
        "georegistration_residual_m": {"mean": float(georeg.mean()), "p95": float(np.percentile(georeg, 95)),
                                       "note": "the survey GPS's fixes about the smoothed track: its scatter; "
                                               "the receiver's slow bias is not in it (no SfM yet)"},
        "compass_bias_deg": [tr.compass_bias_deg for tr in trajectories],
        "compass_bias_applied": [tr.compass_bias_applied for tr in trajectories],
        "intrinsics": {"calibrated": calibrated, "refine_asked": refine_intrinsics},
        "georegistration_sigma_m": round(map_sigma, 3), "passes_per_place": passes,
        "points_per_keyframe": {"mean": float(np.mean(np.diff(db.starts))),
                                "min": int(np.min(np.diff(db.starts)))},
        "landmarks": lm_stats, "footprint_area_m2": footprint.area_m2(),
        "footprint_radius_m": radius_m, "spacing_m": spacing_m,
        "structure": sfm_stats,
        "seconds": round(time.monotonic() - started, 1),
    }
    built = {"command": command, "sessions": [str(p) for p in sessions], "commit": _git_commit(),
             "machine": f"{platform.node()} ({platform.machine()}, {platform.python_version()})",
             "date": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
             "detector": suite["models"]["detector"].format(precision="int8"),
             "sfm": sfm_stats["engine"] if sfm_stats else "none: keyframes geotagged by the smoothed GPS and the compass"}
    write_manifest(out, name=name or out.name, datum=datum, declination_deg=surveys[0].declination_deg,
                   camera={**cam_dict, "distortion": list(cam.distortion)},
                   files={"place_db": "place-db.npz", "landmarks": "landmarks.json", "footprint": "footprint.json",
                          "keyframes": "keyframes.npz", **sfm_files}, built=built, stats=stats)
    stats["bytes"] = sum(f.stat().st_size for f in out.iterdir() if f.is_file())
    MapFolder.load(out)                      # what was written is a map
    return {"map": str(out), "datum": datum.__dict__, **stats, "trajectories": trajectories, "surveys": surveys,
            "rays": rays, "landmark_rows": landmarks}
