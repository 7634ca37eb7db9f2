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
- ``landmarks``: the pose the detected landmarks alone fix, the association (which mapped
  landmark each detection is) chosen with a prior (the caller's filter prior, else the place
  fix, else the edge CNN) and vetoed where the landmarks alone put the pose outside that
  prior's gate: the measurement the loop fuses, independent of the filter.
  Nothing where the landmarks alone cannot fix the pose.

A caller's :class:`Prior` (the loop's filter) only chooses candidates (the place shortlist)
and associates landmarks; no estimate is computed from it.

The suite file (``localization-*.json`` in the models folder, listed in the manifest) names
the member models, the map's datum and declination, the camera intrinsics and the fusion
settings, so a folder of models is self-contained.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..angles import magnetic_from_true_deg, true_from_magnetic_deg, wrap_180
from ..detection.manifest import entry_for
from ..detection.runtime import Detections, Detector
from ..detection.selection import top_two_per_class
from ..geodesy import Datum, enu_to_geodetic, geodetic_to_enu
from .geometric import GeometricConfig, Observation, load_landmark_map, locate
from .place import PlaceDatabase, PlaceRecognizer
from .regressors import EdgeCNN, PaperFFNN, WholeImageRegressor

PAPER_METHODS = ("frcnn_ffnn", "cnn", "alexnet")
EDGE_METHODS = ("edge_cnn", "place", "geometric", "edge", "edge_compass", "landmarks")
ALL_METHODS = PAPER_METHODS + EDGE_METHODS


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


def circular_mean_deg(angles, weights) -> float:
    a = np.radians(np.asarray(angles, np.float64))
    w = np.asarray(weights, np.float64)
    return float(np.degrees(np.arctan2((w * np.sin(a)).sum(), (w * np.cos(a)).sum())) % 360.0)


def fuse_headings(headings_deg, sigmas_deg) -> tuple[float, float]:
    """Inverse-variance fusion of headings (degrees): (heading, sigma)."""
    s = np.asarray(sigmas_deg, np.float64)
    w = 1.0 / np.maximum(s, 1e-6) ** 2
    return circular_mean_deg(headings_deg, w), float(1.0 / math.sqrt(w.sum()))


class LocalizationSuite:
    """The members a suite file names, loaded and checked; :meth:`localize` runs them."""

    def __init__(self, suite_file, *, precision: str = "int8", threads: int | None = None,
                 methods: tuple[str, ...] | None = None):
        self.file = Path(suite_file)
        self.entry = entry_for(self.file)
        cfg = json.loads(self.file.read_text())
        self.config = cfg
        root = self.file.parent
        d = cfg["datum"]
        self.datum = Datum(float(d["lat_deg"]), float(d["lon_deg"]), float(d.get("alt_m", 0.0)))
        self.declination_deg = float(cfg["declination_deg"])
        self.precision = precision

        def member(name):
            return root / cfg["models"][name].format(precision=precision)

        wanted = set(methods or ALL_METHODS)
        unknown = wanted - set(ALL_METHODS)
        if unknown:
            raise ValueError(f"unknown methods {sorted(unknown)}; known: {', '.join(ALL_METHODS)}")
        # by default, a paper method whose model is not in the folder (AlexNet's is too big to
        # ship) is left out and named in ``missing``; asked for by name, it is an error
        self.missing = {m: member(m) for m in PAPER_METHODS
                        if methods is None and not member(m).is_file()}
        wanted -= set(self.missing)
        self.methods = [m for m in ALL_METHODS if m in wanted]
        needs_detector = wanted & {"frcnn_ffnn", "geometric", "edge", "edge_compass", "landmarks"}
        self.detector = Detector(member("detector"), threads=threads) if needs_detector else None
        self.score_threshold = float(cfg.get("score_threshold", 0.5))
        self.ffnn = PaperFFNN(member("frcnn_ffnn"), threads=threads) if "frcnn_ffnn" in wanted else None
        if self.ffnn is not None and list(self.ffnn.entry.get("classes", [])) != list(self.detector.classes):
            raise ValueError(f"{self.ffnn.path.name} was trained on the classes {self.ffnn.entry.get('classes')}, "
                             f"the detector finds {self.detector.classes}: its 72 input slots would not match")
        self.cnn = WholeImageRegressor(member("cnn"), threads=threads) if "cnn" in wanted else None
        self.alexnet = WholeImageRegressor(member("alexnet"), threads=threads) if "alexnet" in wanted else None
        needs_edge_cnn = wanted & {"edge_cnn", "place", "edge", "edge_compass", "landmarks"}   # place: its prior
        self.edge_cnn = EdgeCNN(member("edge_cnn"), threads=threads) if needs_edge_cnn else None
        place_cfg = cfg.get("place", {})
        self.place = None
        if wanted & {"place", "edge", "edge_compass", "landmarks"}:
            db_file = root / cfg["models"]["place"]
            entry_for(db_file)
            self.place = PlaceRecognizer(PlaceDatabase.load(db_file), **place_cfg.get("recognizer", {}))
        self.k_place_pos = float(place_cfg.get("position_factor", 1.0))
        self.k_place_heading = float(place_cfg.get("heading_factor", 1.0))
        geo = cfg["geometric"]
        map_file = root / cfg["landmark_map"]
        entry_for(map_file)                          # the surveyed map is checked like a model
        self.landmarks = load_landmark_map(map_file)
        cam = cfg["camera"]
        self.geometric_cfg = GeometricConfig(fx=float(cam["fx"]), fy=float(cam["fy"]), cx=float(cam["cx"]),
                                             width=int(cam["width"]), **geo.get("solver", {}))
        self.camera_width = int(cam["width"])
        self.k_geo_pos = float(geo.get("position_factor", 1.0))
        self.k_geo_heading = float(geo.get("heading_factor", 1.0))
        fusion = cfg["fusion"]
        self.gate_chi2 = float(fusion.get("gate_chi2", 13.8))
        self.prior_floor_m = float(fusion.get("prior_floor_m", 3.0))
        self.prior_inflation = float(fusion.get("prior_inflation", 1.5))
        self.heading_floor_deg = float(fusion.get("heading_floor_deg", 2.0))
        self.compass_sigma_deg = float(fusion.get("compass_sigma_deg", 2.0))
        self.strong_support = int(fusion.get("strong_support", 20))
        self.free_cost_per_obs = float(fusion.get("free_cost_per_obs", 2.0))
        self.fused_factors = {m: (float(fusion.get(m, {}).get("position_factor", 1.0)),
                                  float(fusion.get(m, {}).get("heading_factor", 1.0)))
                              for m in ("edge", "edge_compass")}

    # -- frames -------------------------------------------------------------------------
    def _from_enu(self, method, e, n, heading_true, sigma=None, sigma_h=None, source="") -> Estimate:
        lat, lon, _ = enu_to_geodetic(e, n, 0.0, self.datum)
        return Estimate(method, float(lat), float(lon), float(magnetic_from_true_deg(heading_true, self.declination_deg)),
                        float(e), float(n), float(heading_true % 360.0), sigma, sigma_h, source)

    def _from_geodetic(self, method, lat, lon, compass_mag) -> Estimate:
        e, n, _ = geodetic_to_enu(lat, lon, self.datum.alt_m, self.datum)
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
        """Every configured method on one image. ``compass_deg``: a magnetic compass reading
        (degrees clockwise from magnetic north), used by ``edge_compass`` only.
        ``exclude_survey_image``: leave that image out of the place database (calibration on
        survey images). ``prior``: the fusion filter's estimate (:class:`Prior`): it shortlists
        the place candidates and associates the ``landmarks`` detections (before the place
        fix, which may be tens of metres off along a street); no estimate is computed from it. ``skip``: stages to leave
        out this frame (``edge_cnn``: the scheduler's first degradation). ``timings``: filled with each stage's seconds
        (``detector``, ``edge_cnn``, ``place``, ``geometric``, ``paper``)."""
        clock = time.perf_counter
        spent = timings if timings is not None else {}
        empty = Detections(np.zeros((0, 4), np.float32), np.zeros(0, np.float32), np.zeros(0, np.int64), [])
        t0 = clock()
        det = self.detector.detect(image_bgr) if self.detector is not None else empty
        spent["detector"] = clock() - t0
        out = LocalizationResult(det)
        est = out.estimates
        scale = image_bgr.shape[1] / self.camera_width
        t0 = clock()
        paper = "paper" not in skip
        if self.ffnn is not None and paper:
            keep = det.scores >= self.score_threshold
            # boxes in the pixels of the 320x240 images the FFNN was trained on
            x = top_two_per_class(det.boxes[keep] / scale, det.scores[keep], det.labels[keep], len(det.classes))
            est["frcnn_ffnn"] = self._from_geodetic("frcnn_ffnn", *self.ffnn.estimate(x))
        if self.cnn is not None and paper:
            est["cnn"] = self._from_geodetic("cnn", *self.cnn.estimate(image_bgr))
        if self.alexnet is not None and paper:
            est["alexnet"] = self._from_geodetic("alexnet", *self.alexnet.estimate(image_bgr))
        if paper and (self.ffnn is not None or self.cnn is not None or self.alexnet is not None):
            spent["paper"] = clock() - t0
        obs = [Observation(o.cls, o.u_px / scale, o.height_px / scale) for o in self.observations(det)] \
            if self.detector is not None else []
        t0 = clock()
        c = self.edge_cnn.estimate(image_bgr) if self.edge_cnn is not None and "edge_cnn" not in skip else None
        if self.edge_cnn is not None and "edge_cnn" not in skip:
            spent["edge_cnn"] = clock() - t0
        if c is not None and "edge_cnn" in self.methods:
            est["edge_cnn"] = self._from_enu("edge_cnn", c["east_m"], c["north_m"], c["heading_deg"],
                                             c["sigma_m"], c["sigma_heading_deg"], "edge_cnn")
        p = None
        t0 = clock()
        if self.place is not None and "place" not in skip:
            hint = None if c is None else (c["east_m"], c["north_m"], c["sigma_m"])
            fix = None
            if prior is not None:                    # the filter's position shortlists, weighs nothing
                fix = self.place.query(image_bgr, exclude=exclude_survey_image, shortlist=prior.position)
            if fix is None:                          # nothing near the filter's position: look everywhere
                fix = self.place.query(image_bgr, exclude=exclude_survey_image, prior=hint)
            if fix is not None:
                p = {"east_m": fix.east_m, "north_m": fix.north_m, "heading_deg": fix.heading_deg,
                     "support": fix.support, "sigma_m": fix.sigma_m * self.k_place_pos,
                     "sigma_heading_deg": fix.sigma_heading_deg * self.k_place_heading}
                if "place" in self.methods:
                    est["place"] = self._from_enu("place", p["east_m"], p["north_m"], p["heading_deg"], p["sigma_m"],
                                                  p["sigma_heading_deg"], "place")
            spent["place"] = clock() - t0
        t0 = clock()
        if "geometric" in self.methods:
            g = locate(obs, self.landmarks, self.geometric_cfg)
            if g is not None:
                est["geometric"] = self._from_enu("geometric", g.east_m, g.north_m, g.heading_deg,
                                                  g.sigma_m * self.k_geo_pos,
                                                  math.sqrt(g.covariance[2, 2]) * self.k_geo_heading, "geometric")
        for method, use_compass in (("edge", False), ("edge_compass", True)):
            if method not in self.methods or (use_compass and compass_deg is None):
                continue
            prior_fix, source = (p, "place") if p is not None else (c, "edge_cnn")
            if prior_fix is None:
                continue
            fused = self._fused(method, prior_fix, source, obs, compass_deg if use_compass else None)
            if fused is not None:
                est[method] = fused
        if "landmarks" in self.methods and obs:
            own = self._landmarks(obs, p, prior, c)
            if own is not None:
                est["landmarks"] = own
        spent["geometric"] = clock() - t0
        return out

    def _landmarks(self, obs: list[Observation], place: dict | None, prior: Prior | None,
                   cnn: dict | None) -> Estimate | None:
        """The pose the landmarks alone fix, associated with the best prior at hand: the filter's
        (metres, where the place fix may be tens of metres off along a street), else the place
        fix, else the edge CNN's. None where they cannot fix it or
        the association is ambiguous."""
        if prior is not None:
            hint = (prior.east_m, prior.north_m, prior.sigma_m, prior.heading_deg, prior.heading_sigma_deg)
        elif place is not None:
            hint = (place["east_m"], place["north_m"], place["sigma_m"], place["heading_deg"],
                    place["sigma_heading_deg"])
        elif cnn is not None:
            hint = (cnn["east_m"], cnn["north_m"], cnn["sigma_m"], cnn["heading_deg"], cnn["sigma_heading_deg"])
        else:
            return None
        e, n, sigma, heading, sigma_h = hint
        sigma = max(sigma * self.prior_inflation, self.prior_floor_m)
        sigma_h = max(sigma_h, self.heading_floor_deg)
        cfg = replace(self.geometric_cfg, compass_sigma_deg=sigma_h)
        g = locate(obs, self.landmarks, cfg, compass_deg=heading, prior=(e, n, sigma), own_covariance=True)
        if g is None or g.ambiguous:
            return None
        # the landmarks alone must confirm the association's place: a pose they fix elsewhere
        # (a poorly conditioned pair, a mirror solution) is no fix (a veto, never a pull)
        d2 = ((g.east_m - e) ** 2 + (g.north_m - n) ** 2) / (sigma ** 2 + g.sigma_m ** 2)
        dh = abs(wrap_180(g.heading_deg - heading)) / math.hypot(sigma_h, math.sqrt(g.covariance[2, 2]))
        if d2 > self.gate_chi2 or dh > 3.3:
            return None
        return self._from_enu("landmarks", g.east_m, g.north_m, g.heading_deg, g.sigma_m * self.k_geo_pos,
                              math.sqrt(g.covariance[2, 2]) * self.k_geo_heading, "landmarks")

    def _fused(self, method: str, prior: dict, source: str, obs: list[Observation],
               compass_mag: float | None) -> Estimate | None:
        """The geometric solve with ``prior`` (a place or edge-CNN fix) and a heading
        measurement (the compass, else the prior's heading); the prior where the geometry
        fails or disagrees."""
        k_pos, k_head = self.fused_factors[method]
        if compass_mag is not None:
            hint = float(true_from_magnetic_deg(compass_mag, self.declination_deg))
            hint_sigma = self.compass_sigma_deg
        else:
            hint, hint_sigma = prior["heading_deg"], max(prior["sigma_heading_deg"], self.heading_floor_deg)
        prior_sigma = max(prior["sigma_m"] * self.prior_inflation, self.prior_floor_m)
        cfg = replace(self.geometric_cfg, compass_sigma_deg=hint_sigma)
        g = locate(obs, self.landmarks, cfg, compass_deg=hint,
                   prior=(prior["east_m"], prior["north_m"], prior_sigma)) if obs else None
        if g is not None:
            # the geometric fix must lie where the prior allows (its own sigma only: a wide,
            # ambiguous geometric covariance must not open the gate)
            d2 = ((g.east_m - prior["east_m"]) ** 2 + (g.north_m - prior["north_m"]) ** 2) / prior_sigma ** 2
            if d2 <= self.gate_chi2 and not g.ambiguous:
                h, sh = g.heading_deg, math.sqrt(g.covariance[2, 2])
                if compass_mag is not None and abs(wrap_180(h - hint)) > 3.0 * hint_sigma:
                    h, sh = hint, hint_sigma     # the compass disagrees with the geometry: trust the compass
                return self._from_enu(method, g.east_m, g.north_m, h, g.sigma_m * k_pos, sh * k_head,
                                      "geometric+" + source)
        # a weak prior (the edge CNN, or a place few matches support) that the landmarks
        # contradict: the landmarks alone, where they fix the pose unambiguously
        weak = source != "place" or prior.get("support", 0) < self.strong_support
        if weak and obs and len({o.cls for o in obs}) >= 2:
            free = locate(obs, self.landmarks, cfg, compass_deg=hint if compass_mag is not None else None)
            if free is not None and not free.ambiguous and free.cost <= self.free_cost_per_obs * len(obs):
                return self._from_enu(method, free.east_m, free.north_m, free.heading_deg, free.sigma_m * k_pos,
                                      math.sqrt(free.covariance[2, 2]) * k_head, "geometric")
        if compass_mag is not None:
            h, sh = fuse_headings([prior["heading_deg"], hint], [prior["sigma_heading_deg"], hint_sigma])
        else:
            h, sh = prior["heading_deg"], prior["sigma_heading_deg"]
        return self._from_enu(method, prior["east_m"], prior["north_m"], h, prior["sigma_m"], sh, source)


def find_suite(models_dir) -> Path:
    """The suite file of a models folder (``localization-*.json``; the only one, or an error)."""
    found = sorted(Path(models_dir).glob("localization-*.json"))
    if not found:
        raise FileNotFoundError(f"{models_dir}: no localization-*.json suite file (see README: Shipped models)")
    if len(found) > 1:
        raise ValueError(f"{models_dir}: several suite files ({', '.join(p.name for p in found)}); name one with --suite")
    return found[0]

