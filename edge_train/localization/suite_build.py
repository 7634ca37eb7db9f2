"""Writes the suite file (``models/localization-NAME.json``) and calibrates the stated
uncertainties of the place, geometric and fused localizers on the validation images (the
tenth of the training images the edge CNN held out, so they also chose its best epoch:
slightly optimistic; each is left out of the place database while it is queried): each sigma is scaled so that 68.3 % of per-axis position errors and of
heading errors fall within it there."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from edge.detection.manifest import upsert_entry
from edge_tools.localization.metrics import calibration_factor

from .pipeline import _camera, _entry, ship_landmark_map

CALIBRATED = ("place", "geometric", "edge", "edge_compass")


def _write_suite(models: Path, name: str, config: dict, command: str) -> Path:
    f = models / f"localization-{name}.json"
    f.write_text(json.dumps(config, indent=1) + "\n")
    upsert_entry(models / "manifest.json", _entry(f"localization-{name}", f, "localization-suite", "edge", "n/a",
                                                  command, members=config["models"]))
    return f


def _factors(estimates, samples, sources: str = "") -> tuple[float, float, int]:
    """Sigma factors from the estimates (of the sources starting with ``sources``: those the
    factor will scale at run time)."""
    pairs = [(e, s) for e, s in zip(estimates, samples) if e is not None and e.source.startswith(sources)]
    if len(pairs) < 10:
        return 1.0, 1.0, len(pairs)
    de = np.array([abs(e.east_m - s.east_m) for e, s in pairs])
    dn = np.array([abs(e.north_m - s.north_m) for e, s in pairs])
    sig = np.array([e.sigma_m for e, _ in pairs])
    dh = np.array([abs((e.heading_deg - s.true_heading_deg + 180) % 360 - 180) for e, s in pairs])
    sh = np.array([e.sigma_heading_deg for e, _ in pairs])
    return (calibration_factor(np.concatenate([de, dn]), np.concatenate([sig, sig])),
            calibration_factor(dh, sh), len(pairs))


def build_suite(data, models, name: str, detector: str, command: str, threads: int = 2, progress=print) -> Path:
    from edge_tools.localization.dataset import load_geo_set
    from edge.localization.suite import LocalizationSuite

    from .edge_cnn import split_train_val

    models = Path(models)
    ship_landmark_map(data, models, name, command)
    gs = load_geo_set(data, "train")
    from edge.detection.manifest import entry_for
    cnn_entry = entry_for(models / f"edge-cnn-{name}.int8.onnx")
    _, val = split_train_val(gs.samples, float(cnn_entry["training"]["val_fraction"]))
    config = {
        "datum": {"lat_deg": gs.datum.lat_deg, "lon_deg": gs.datum.lon_deg, "alt_m": gs.datum.alt_m},
        "declination_deg": gs.declination_deg,
        "camera": _camera(data),
        "score_threshold": 0.5,
        "models": {"detector": detector, "frcnn_ffnn": f"ffnn-{name}.{{precision}}.onnx",
                   "cnn": f"cnn-{name}.{{precision}}.onnx", "alexnet": f"alexnet-{name}.{{precision}}.onnx",
                   "edge_cnn": f"edge-cnn-{name}.{{precision}}.onnx", "place": f"place-db-{name}.npz"},
        "landmark_map": f"landmarks-{name}.json",
        "place": {"recognizer": {"candidates": 12, "min_inliers": 8}},
        "geometric": {"solver": {}},
        "fusion": {"gate_chi2": 13.8, "prior_floor_m": 3.0, "prior_inflation": 1.5, "heading_floor_deg": 2.0,
                   "compass_sigma_deg": 2.0},
        "calibration": {"images": len(val), "data": str(data),
                        "target": "68.3 % of per-axis position errors and of heading errors within one sigma"},
    }
    f = _write_suite(models, name, config, command)
    images = [cv2.imread(str(s.image), cv2.IMREAD_COLOR) for s in val]
    if any(i is None for i in images):
        raise OSError("some validation images cannot be read")
    for stage, methods in ((1, ("place", "geometric")), (2, ("edge", "edge_compass"))):
        suite = LocalizationSuite(f, precision="int8", threads=threads, methods=methods)
        per = {m: [] for m in methods}
        for img, s in zip(images, val):
            res = suite.localize(img, compass_deg=s.compass_deg, exclude_survey_image=s.image.name)
            for m in methods:
                per[m].append(res.estimates.get(m))
        for m in methods:
            # the fused methods' factors scale their geometric branches only (the priors
            # they fall back to carry their own calibrated sigmas)
            kp, kh, n = _factors(per[m], val, "geometric" if m in ("edge", "edge_compass") else "")
            progress(f"calibration stage {stage}: {m}: sigma factors {kp:.2f} (position), {kh:.2f} (heading) "
                     f"from {n} validation images")
            block = config["fusion"].setdefault(m, {}) if m in ("edge", "edge_compass") else config[m]
            block["position_factor"], block["heading_factor"] = kp, kh
        f = _write_suite(models, name, config, command)
    progress(f"wrote {f}")
    return f
