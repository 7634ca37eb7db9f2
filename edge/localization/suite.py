"""Every localizer behind one call: :meth:`LocalizationSuite.localize` takes an image (BGR) and
optionally a magnetic compass reading, runs the detector once, and returns each method's
estimate with its uncertainty.

Methods (keys):
- ``frcnn_ffnn``: the paper's FFNN on the detector's top two boxes per class (score >= 0.5,
  MATLAB's detection threshold);
- ``cnn``, ``alexnet``: the paper's whole-image regressors;
- ``edge_cnn``: the edge whole-image CNN (ENU, (sin, cos) heading, calibrated sigmas);
- ``place``: visual place recognition against the survey images (:mod:`.place`);
- ``geometric``: bearings and sizes of detected landmarks against the surveyed map, no prior;
- ``edge``: the place fix (else the edge CNN) as the prior of the geometric localizer: its
  position (sigma inflated, floored) picks the data association and its heading enters the
  solve as a heading measurement; the geometric solution is kept when a chi-square gate finds
  it consistent with the prior, else the prior stands. From a single image, no GPS, no
  compass;
- ``edge_compass``: the same with the compass reading as the heading measurement;
- ``structure``: the camera's pose from the image's features matched to a built map's 3D points
  (PnP with RANSAC, :mod:`.structure`); the keyframes whose points are candidates are those
  near the caller's prior, else those a vote of the frame's features over every map point names;
  the pose is the matches' alone. Only with a map that holds structure (``edge map build``,
  COLMAP);
- ``landmarks``: the pose the detected landmarks alone fix, the association (which mapped
  landmark each detection is) chosen with a prior (the caller's filter prior, else the place
  fix) and vetoed where the landmarks alone put the pose outside that
  prior's gate: the measurement the loop fuses, independent of the filter.
  Nothing where the landmarks alone cannot fix the pose.

A caller's :class:`Prior` (the loop's filter) only chooses candidates (the place shortlist)
and associates landmarks; no estimate is computed from it.

The suite file (``localization-*.json`` in the models folder, listed in the manifest) names
the member models, the fusion settings and its own street (the datum and declination, the camera
intrinsics, the landmark map and the place database the simulated street's models were trained
with). A map (:class:`~edge.map.folder.MapFolder`, ``edge map build``) replaces the place: its
datum, declination, camera, landmarks, place database and footprint; the models trained on the
suite's street (``PLACE_BOUND``: they regress its coordinates) are then left out, unless the map
is of that street (its footprint holds the suite's survey places: one built from the street's
survey drives, ``scripts/build_street_map.py``).

Evidence: ``landmarks`` associates detections with a prior (the caller's, else this frame's
place match), never with a regressor's guess, so detections alone never make a fix; every
estimate carries ``support``, the inliers of this frame's place match (0: none).
"""

from __future__ import annotations

import json
import math
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..angles import magnetic_from_true_deg, true_from_magnetic_deg, wrap_180
from ..detection.manifest import entry_for
from ..detection.runtime import Detections, Detector
from ..detection.selection import top_two_per_class
from ..geodesy import Datum, geodetic_to_local, local_to_geodetic
from ..intrinsics import CameraIntrinsics
from .combine import CombineSettings, Pose, landmarks_alone, with_prior
from .geometric import GeometricConfig, Observation, load_landmark_map, locate
from .place import PlaceDatabase, PlaceRecognizer
from .structure import StructureConfig, StructureLocalizer, StructureMap
from ..map.folder import MapFolder
from ..map.footprint import DEFAULT_RADIUS_M, Footprint
from .regressors import EdgeCNN, PaperFFNN, WholeImageRegressor

PAPER_METHODS = ("frcnn_ffnn", "cnn", "alexnet")
PLACE_USERS = frozenset({"place", "edge", "edge_compass", "landmarks"})   # the methods that use the place fix
EDGE_METHODS = ("edge_cnn", "place", "geometric", "edge", "edge_compass", "landmarks", "structure")
ALL_METHODS = PAPER_METHODS + EDGE_METHODS
PLACE_BOUND = ("frcnn_ffnn", "cnn", "alexnet", "edge_cnn")   # trained on the suite's street: its coordinates
STREET_COVERED = 0.9   # of the suite's survey places inside a map's footprint: the map is of its street


@dataclass
class Estimate:
    """One method's estimate. Position in both frames (WGS84 degrees; ENU metres of the
    suite's datum); ``compass_deg`` magnetic and ``heading_deg`` true, clockwise from north.
    ``sigma_m`` is the one-sigma error per horizontal axis (m), ``sigma_heading_deg`` the
    heading's; None where the method states none (the paper's)."""

    method: str
    latitude: float
    longitude: float
    compass_deg: float
    east_m: float
    north_m: float
    heading_deg: float
    sigma_m: float | None = None
    sigma_heading_deg: float | None = None
    source: str = ""
    support: int = 0              # inliers of this frame's place match behind it (0: none)
    map_model: int | None = None  # the map model the fix was made against, where the map says
    map_sigma_m: float | None = None  # the part of ``sigma_m`` that is that model's placement (m)


@dataclass(frozen=True)
class Prior:
    """The caller's estimate (the loop's filter): ENU metres of the suite's datum, true heading
    degrees, one-sigma per axis. It chooses place candidates and landmark associations only."""

    east_m: float
    north_m: float
    sigma_m: float
    heading_deg: float
    heading_sigma_deg: float

    @property
    def position(self) -> tuple[float, float, float]:
        return (self.east_m, self.north_m, self.sigma_m)


@dataclass
class LocalizationResult:
    detections: Detections
    estimates: dict[str, Estimate] = field(default_factory=dict)


class LocalizationSuite:
    """The members a suite file names, loaded and checked; :meth:`localize` runs their stages in
    order. The fusion policy (how the fixes and the landmarks combine) is :mod:`.combine`'s."""

    def __init__(self, suite_file, *, precision: str = "int8", threads: int | None = None,
                 methods: tuple[str, ...] | None = None, map_dir=None, members: dict[str, str] | None = None):
        """``members``: model files that stand in for the suite's own (key as in the suite's
        ``models``, a file name in the suite's folder, ``{precision}`` allowed), e.g. an
        ablation's CNN."""
        try:
            self._load(suite_file, precision, threads, methods, map_dir, members or {})
        except (KeyError, TypeError, AttributeError, IndexError) as exc:   # JSON of the wrong shape
            raise ValueError(f"{suite_file}: a malformed suite file ({type(exc).__name__}: {exc})") from None

    def _load(self, suite_file, precision, threads, methods, map_dir, members) -> None:
        self.file = Path(suite_file)
        self.entry = entry_for(self.file)
        cfg = json.loads(self.file.read_text())
        unknown = sorted(set(members) - set(cfg["models"]))
        if unknown:
            raise ValueError(f"{self.file}: no member {', '.join(unknown)} to replace "
                             f"(members: {', '.join(cfg['models'])})")
        cfg["models"] = {**cfg["models"], **members}
        files = member_files(self.file, cfg["models"], precision)
        self.config = cfg
        root = self.file.parent
        self.map = MapFolder.load(map_dir) if map_dir else None
        d = cfg["datum"]
        self.street_datum = Datum(float(d["lat_deg"]), float(d["lon_deg"]), float(d.get("alt_m", 0.0)))  # its ENU
        if self.map is not None:
            self.datum, self.declination_deg = self.map.datum, self.map.declination_deg
        else:
            self.datum, self.declination_deg = self.street_datum, float(cfg["declination_deg"])
        self.precision = precision
        # a built map's own error (its survey GPS's bias, averaged): part of every fix made in it
        self.map_sigma_m = float((self.map.manifest.get("stats") or {}).get("georegistration_sigma_m", 0.0)) \
            if self.map is not None else 0.0

        wanted = set(methods or ALL_METHODS)
        unknown = wanted - set(ALL_METHODS)
        if unknown:
            raise ValueError(f"unknown methods {sorted(unknown)}; known: {', '.join(ALL_METHODS)}")
        # by default, a paper method whose model is not in the folder (AlexNet's is too big to
        # ship) is left out and named in ``missing``; asked for by name, it is an error
        self.missing = {m: files[m] for m in PAPER_METHODS
                        if methods is None and not files[m].is_file()}
        wanted -= set(self.missing)
        # on a map of another place, the models that regress the suite's street say nothing; on a
        # map of their street (the shipped one, built from its surveys) they are kept
        self.map_of_street = self.map is not None and self._map_covers_street(cfg, root)
        self.place_bound_left_out = sorted(wanted & set(PLACE_BOUND)) \
            if self.map is not None and not self.map_of_street else []
        wanted -= set(self.place_bound_left_out)
        # structure needs a map that holds it: left out otherwise (the reason kept for the report)
        has_structure = self.map is not None and "structure" in self.map.manifest["files"]
        self.structure_left_out = None
        if "structure" in wanted and not has_structure:
            self.structure_left_out = ("no map" if self.map is None else
                                       "the map holds no structure (edge map build with the mapping extra)")
            wanted.discard("structure")
        self.methods = [m for m in ALL_METHODS if m in wanted]
        self.place_used = bool(wanted & PLACE_USERS)   # a method uses the place fix itself
        needs_detector = wanted & {"frcnn_ffnn", "geometric", "edge", "edge_compass", "landmarks"}
        self.detector = Detector(files["detector"], threads=threads) if needs_detector else None
        self.score_threshold = float(cfg.get("score_threshold", 0.5))
        self.ffnn = PaperFFNN(files["frcnn_ffnn"], threads=threads) if "frcnn_ffnn" in wanted else None
        if self.ffnn is not None and list(self.ffnn.entry.get("classes", [])) != list(self.detector.classes):
            raise ValueError(f"{self.ffnn.path.name} was trained on the classes {self.ffnn.entry.get('classes')}, "
                             f"the detector finds {self.detector.classes}: its 72 input slots would not match")
        self.cnn = WholeImageRegressor(files["cnn"], threads=threads) if "cnn" in wanted else None
        self.alexnet = WholeImageRegressor(files["alexnet"], threads=threads) if "alexnet" in wanted else None
        needs_edge_cnn = wanted & {"edge_cnn", "place", "edge", "edge_compass", "landmarks"}   # place: its prior
        # its guess is the place search's hint on its own street only; on a map of another place it says nothing
        self.edge_cnn = EdgeCNN(files["edge_cnn"], threads=threads) \
            if needs_edge_cnn and (self.map is None or self.map_of_street) else None
        place_cfg = cfg.get("place", {})
        self.place = None
        if self.map is not None:
            db_file, map_file, cam = self.map.file("place_db"), self.map.file("landmarks"), self.map.camera
        else:
            db_file, map_file, cam = root / cfg["models"]["place"], root / cfg["landmark_map"], cfg["camera"]
            if db_file.is_file() or wanted & {"place", "edge", "edge_compass", "landmarks"}:
                entry_for(db_file)
            entry_for(map_file)                      # the surveyed map is checked like a model
        db = None
        if wanted & {"place", "edge", "edge_compass", "landmarks", "structure"}:   # structure: the keyframes' poses
            db = PlaceDatabase.load(db_file)
            if self.place_used:
                self.place = PlaceRecognizer(db, **place_cfg.get("recognizer", {}))
        self.landmarks = load_landmark_map(map_file)
        self.structure = None
        if "structure" in wanted:
            st = cfg.get("structure", {})
            self.structure = StructureLocalizer(StructureMap.load(self.map.file("structure")), self.map.camera,
                                                StructureConfig(**st.get("localizer", {})))
            self.structure_candidates = int(st.get("candidates", 20))
            self.structure_floor = (float(st.get("min_sigma_m", 0.3)), float(st.get("min_sigma_heading_deg", 0.5)))
            self.keyframe_poses = db.poses
            self.keyframe_has_points = np.diff(self.structure.map.starts) > 0   # reconstructed and kept
            if len(self.structure.map.starts) - 1 != len(db.poses):
                raise ValueError(f"{self.map.root}: the structure's keyframes ({len(self.structure.map.starts) - 1}) "
                                 f"are not the place database's ({len(db.poses)}): rebuild the map")
        if self.map is not None:
            self.footprint = self.map.footprint
        else:                                    # the suite's street: where its survey images were taken
            radius = float(cfg.get("footprint_radius_m", DEFAULT_RADIUS_M))
            if db is None and db_file.is_file():
                db = PlaceDatabase.load(db_file)
            where = db.poses[:, :2] if db is not None else \
                np.array([(lm.east_m, lm.north_m) for lm in self.landmarks])   # no survey images: its landmarks
            self.footprint = Footprint(where, radius if db is not None else 2.0 * radius)
        self.k_place_pos = float(place_cfg.get("position_factor", 1.0))
        self.k_place_heading = float(place_cfg.get("heading_factor", 1.0))
        geo = cfg["geometric"]
        self.geometric_cfg = GeometricConfig(fx=float(cam["fx"]), fy=float(cam["fy"]), cx=float(cam["cx"]),
                                             width=int(cam["width"]), **geo.get("solver", {}))
        self.camera_width = int(cam["width"])
        self.camera = CameraIntrinsics.from_json(cam)        # of the frames it localizes
        self.combine = CombineSettings.from_suite(cfg)

    def _map_covers_street(self, cfg: dict, root: Path) -> bool:
        """Is the map of the suite's own street? Where :data:`STREET_COVERED` of the places
        the suite's survey images were taken (its place database's poses, the street the
        regressors learnt) lie inside the map's footprint."""
        db_file = root / cfg["models"]["place"]
        if not db_file.is_file():
            return False
        with np.load(db_file, allow_pickle=False) as z:
            poses = np.asarray(z["poses"], np.float64).reshape(-1, 3)
        if not len(poses):
            return False
        east, north = geodetic_to_local(*local_to_geodetic(poses[:, 0], poses[:, 1], self.street_datum), self.datum)
        inside = sum(self.map.footprint.contains(float(e), float(n)) for e, n in zip(east, north))
        return inside >= STREET_COVERED * len(poses)

    def _street_to_map(self, east_m: float, north_m: float) -> tuple[float, float]:
        """ENU metres of the suite's street's datum to those of the map's (an identity without a map)."""
        if self.datum == self.street_datum:
            return east_m, north_m
        lat, lon = local_to_geodetic(east_m, north_m, self.street_datum)
        e, n = geodetic_to_local(lat, lon, self.datum)
        return float(e), float(n)

    # -- frames -------------------------------------------------------------------------
    def _estimate(self, method: str, pose: Pose, source: str, support: int = 0,
                  map_sigma_m: float | None = None, map_model: int | None = None) -> Estimate:
        """``map_sigma_m``: the map's own error where the fix was made (default: the map's sigma);
        ``map_model``: the map model that error belongs to, where the map says (the same error
        for every fix against it)."""
        m = self.map_sigma_m if map_sigma_m is None else map_sigma_m
        sigma = pose.sigma_m if pose.sigma_m is None else math.hypot(pose.sigma_m, m)
        est = self._from_enu(method, pose.east_m, pose.north_m, pose.heading_deg, sigma,
                             pose.sigma_heading_deg, source)
        est.support = int(support)
        if map_model is not None and m > 0:
            est.map_model, est.map_sigma_m = int(map_model), float(m)
        return est

    def _from_enu(self, method, e, n, heading_true, sigma=None, sigma_h=None, source="") -> Estimate:
        lat, lon = local_to_geodetic(e, n, self.datum)
        return Estimate(method, float(lat), float(lon), float(magnetic_from_true_deg(heading_true, self.declination_deg)),
                        float(e), float(n), float(heading_true % 360.0), sigma, sigma_h, source)

    def _from_geodetic(self, method, lat, lon, compass_mag) -> Estimate:
        e, n = geodetic_to_local(lat, lon, self.datum)
        return Estimate(method, float(lat), float(lon), float(compass_mag % 360.0), float(e), float(n),
                        float(true_from_magnetic_deg(compass_mag, self.declination_deg)), source="network")

    # -- the call -----------------------------------------------------------------------
    def observations(self, det: Detections) -> list[Observation]:
        keep = det.scores >= self.score_threshold
        names = det.classes
        return [Observation(names[int(k) - 1], float((b[0] + b[2]) / 2), float(b[3] - b[1]))
                for b, k in zip(det.boxes[keep], det.labels[keep])]

    def localize(self, image_bgr: np.ndarray, compass_deg: float | None = None,
                 exclude_survey_image: str | None = None, prior: Prior | None = None,
                 skip: frozenset[str] | set[str] = frozenset(), timings: dict | None = None) -> LocalizationResult:
        """Every configured method on one image, stage by stage (``detector``, ``paper``,
        ``edge_cnn``, ``place``, ``geometric``; each stage's seconds into ``timings``).
        ``compass_deg``: a magnetic compass reading (degrees clockwise from magnetic north),
        used by ``edge_compass`` only. ``exclude_survey_image``: leave that image out of the
        place database (calibration on survey images). ``prior``: the fusion filter's estimate
        (:class:`Prior`): it shortlists the place candidates and associates the ``landmarks``
        detections (before the place fix, which may be tens of metres off along a street); no
        estimate is computed from it. ``skip``: stages to leave out this frame (``edge_cnn``,
        ``paper``: the scheduler's first degradation)."""
        spent = timings if timings is not None else {}
        with _timed(spent, "detector"):
            det = self.detector.detect(image_bgr) if self.detector is not None else _NO_DETECTIONS
        out = LocalizationResult(det)
        scale = image_bgr.shape[1] / self.camera_width
        if "paper" not in skip and (self.ffnn is not None or self.cnn is not None or self.alexnet is not None):
            with _timed(spent, "paper"):
                self._paper(image_bgr, det, scale, out.estimates)
        obs = [Observation(o.cls, o.u_px / scale, o.height_px / scale) for o in self.observations(det)] \
            if self.detector is not None else []
        cnn = None
        if self.edge_cnn is not None and "edge_cnn" not in skip:
            with _timed(spent, "edge_cnn"):
                cnn = self._edge_cnn(image_bgr, out.estimates)
        place = None
        if self.place is not None and "place" not in skip and self.place_used:
            with _timed(spent, "place"):
                place = self._place(image_bgr, exclude_survey_image, prior, cnn, out.estimates)
        if self.structure is not None:
            with _timed(spent, "structure"):
                self._structure(image_bgr, prior, out.estimates)
        if self.detector is not None or "geometric" in self.methods:
            with _timed(spent, "geometric"):
                self._geometric(obs, place, cnn, prior, compass_deg, out.estimates)
        return out

    # -- the stages ------------------------------------------------------------------------
    def _paper(self, image_bgr, det: Detections, scale: float, est: dict) -> None:
        if self.ffnn is not None:
            keep = det.scores >= self.score_threshold
            # boxes in the pixels of the 320x240 images the FFNN was trained on
            x = top_two_per_class(det.boxes[keep] / scale, det.scores[keep], det.labels[keep], len(det.classes))
            est["frcnn_ffnn"] = self._from_geodetic("frcnn_ffnn", *self.ffnn.estimate(x))
        if self.cnn is not None:
            est["cnn"] = self._from_geodetic("cnn", *self.cnn.estimate(image_bgr))
        if self.alexnet is not None:
            est["alexnet"] = self._from_geodetic("alexnet", *self.alexnet.estimate(image_bgr))

    def _edge_cnn(self, image_bgr, est: dict) -> Pose:
        c = self.edge_cnn.estimate(image_bgr)
        e, n = self._street_to_map(c["east_m"], c["north_m"])    # it regresses its street's ENU
        pose = Pose(e, n, c["heading_deg"], c["sigma_m"], c["sigma_heading_deg"])
        if "edge_cnn" in self.methods:
            est["edge_cnn"] = self._estimate("edge_cnn", pose, "edge_cnn")
        return pose

    def _place(self, image_bgr, exclude: str | None, prior: Prior | None, cnn: Pose | None,
               est: dict) -> Pose | None:
        """The place fix as a pose (the filter's prior shortlists its candidates, else the edge
        CNN's guess weighs them)."""
        fix = None
        if prior is not None:                    # the filter's position shortlists, weighs nothing
            fix = self.place.query(image_bgr, exclude=exclude, shortlist=prior.position)
        if fix is None:                          # nothing near the filter's position: look everywhere
            hint = None if cnn is None else (cnn.east_m, cnn.north_m, cnn.sigma_m)
            fix = self.place.query(image_bgr, exclude=exclude, prior=hint)
        if fix is None:
            return None
        pose = Pose(fix.east_m, fix.north_m, fix.heading_deg, fix.sigma_m * self.k_place_pos,
                    fix.sigma_heading_deg * self.k_place_heading, fix.support)
        if "place" in self.methods:
            est["place"] = self._estimate("place", pose, "place", fix.support)
        return pose

    def structure_keyframes(self, prior: Prior) -> np.ndarray:
        """The keyframes near the prior whose 3D points are this frame's candidates: within 3
        sigma + 10 m, facing within 60 degrees where the prior's heading is known to 30, and
        holding points (reconstructed in a model that was kept), the nearest first."""
        poses = self.keyframe_poses
        d = np.hypot(poses[:, 0] - prior.east_m, poses[:, 1] - prior.north_m)
        ok = (d <= 3.0 * prior.sigma_m + 10.0) & self.keyframe_has_points
        if prior.heading_sigma_deg < 30.0:
            ok &= np.abs(wrap_180(poses[:, 2] - prior.heading_deg)) < 60.0
        idx = np.flatnonzero(ok)
        return idx[np.argsort(d[idx], kind="stable")][: self.structure_candidates]

    def _structure(self, image_bgr, prior: Prior | None, est: dict) -> None:
        """The structure fix: the keyframes near the filter's prior first, where it offers one;
        where they fix nothing, the candidates a vote of the frame's features over every map point
        names (:meth:`~.structure.StructureLocalizer.candidates_anywhere`), so a filter that is
        wrong (placed on a multipath fix, say) cannot hide the right place. Either way the pose is
        the matches' own: the prior chooses where to look and weighs nothing."""
        st = self.structure
        pts, desc = st.features(image_bgr)
        f, keyframes = None, np.zeros(0, np.int64)
        if prior is not None:
            keyframes = self.structure_keyframes(prior)
            if len(keyframes):
                f = st.solve(pts, desc, keyframes)
        if f is None:
            tried = keyframes
            for keyframes in st.candidates_anywhere(desc):
                if np.isin(keyframes, tried).all():
                    continue
                f = st.solve(pts, desc, keyframes)
                if f is not None:
                    break
        if f is None:
            return
        floor_m, floor_h = self.structure_floor
        pose = Pose(f.east_m, f.north_m, f.heading_deg, max(f.sigma_m, floor_m), max(f.sigma_heading_deg, floor_h))
        # the points' own placement error where the map states it (models tied to the long ones
        # keep less of the survey's bias than the map's sigma says of every place): the model
        # most inliers belong to, else the candidate keyframes' median
        model, sigma = f.model, st.map.model_sigma_m(f.model)
        if sigma is None:
            model, sigma = None, st.map.placement_sigma_m(keyframes)
        est["structure"] = self._estimate("structure", pose, "structure", f.inliers, sigma, model)

    def _geometric(self, obs: list[Observation], place: Pose | None, cnn: Pose | None, prior: Prior | None,
                   compass_deg: float | None, est: dict) -> None:
        s = self.combine
        support = place.support if place is not None else 0
        if "geometric" in self.methods:
            g = locate(obs, self.landmarks, self.geometric_cfg)
            if g is not None:
                k_pos, k_head = s.geometric_factors
                est["geometric"] = self._estimate("geometric", Pose(
                    g.east_m, g.north_m, g.heading_deg, g.sigma_m * k_pos, math.sqrt(g.covariance[2, 2]) * k_head),
                    "geometric")
        for method, use_compass in (("edge", False), ("edge_compass", True)):
            if method not in self.methods or (use_compass and compass_deg is None):
                continue
            base, source = (place, "place") if place is not None else (cnn, "edge_cnn")
            if base is None:
                continue
            compass_true = float(true_from_magnetic_deg(compass_deg, self.declination_deg)) if use_compass else None
            fused = with_prior(method, obs, self.landmarks, self.geometric_cfg, s, base, source, compass_true)
            if fused is not None:
                est[method] = self._estimate(method, *fused, support=support)
        if "landmarks" in self.methods and obs:
            # the association's prior: the filter's, else this frame's place match; never a
            # regressor's guess (it answers somewhere on its street for any image, and detections
            # of look-alike classes would then "confirm" it)
            hint = (Pose(prior.east_m, prior.north_m, prior.heading_deg, prior.sigma_m, prior.heading_sigma_deg)
                    if prior is not None else place)
            own = landmarks_alone(obs, self.landmarks, self.geometric_cfg, s, hint) if hint is not None else None
            if own is not None:
                est["landmarks"] = self._estimate("landmarks", own, "landmarks", support)


_NO_DETECTIONS = Detections(np.zeros((0, 4), np.float32), np.zeros(0, np.float32), np.zeros(0, np.int64), [])


@contextmanager
def _timed(spent: dict, stage: str):
    t0 = time.perf_counter()
    try:
        yield
    finally:
        spent[stage] = time.perf_counter() - t0


def member_files(suite_file, models: dict, precision: str) -> dict[str, Path]:
    """Each member's file (key as in the suite file's ``models``; in its folder, ``{precision}``
    filled in); ValueError naming the member where a name is not a file name."""
    suite_file = Path(suite_file)
    out = {}
    for key, name in models.items():
        if not isinstance(name, str) or not name:
            raise ValueError(f"{suite_file}: member {key!r} is not a file name")
        try:
            out[key] = suite_file.parent / name.format(precision=precision)
        except (KeyError, IndexError, ValueError):
            raise ValueError(f"{suite_file}: member {key!r} ({name!r}) may hold no placeholder but "
                             "{precision}") from None
    return out


def find_suite(models_dir) -> Path:
    """The suite file of a models folder (``localization-*.json``; the only one, or an error)."""
    found = sorted(Path(models_dir).glob("localization-*.json"))
    if not found:
        raise FileNotFoundError(f"{models_dir}: no localization-*.json suite file (see README: Shipped models)")
    if len(found) > 1:
        raise ValueError(f"{models_dir}: several suite files ({', '.join(p.name for p in found)}); name one with --suite")
    return found[0]

