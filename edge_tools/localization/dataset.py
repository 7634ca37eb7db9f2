"""Geotagged image sets for localization: ``geotags.csv`` beside a detection data set.

Each row gives the recorded geotag (``latitude``, ``longitude`` degrees WGS84; ``compass``
degrees clockwise from magnetic north), which is what the paper trains on and what a
dataset of real photos holds. The simulator also writes the truth (``east_m``, ``north_m``
ENU metres from the datum in ``dataset.json``; ``heading_true_deg``, ``heading_mag_deg``;
``true_latitude``, ``true_longitude``). Evaluation compares against the truth where it
exists, else against the geotag.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from edge.angles import wrap_180
from ..detection.datasets import load_detection_set
from edge.geodesy import Datum, geodetic_to_local, local_to_geodetic


@dataclass
class GeoSample:
    image: Path
    boxes: np.ndarray            # (n, 4) x1 y1 x2 y2 px (labelled)
    labels: np.ndarray           # (n,) 1..K
    latitude: float              # recorded geotag, degrees
    longitude: float
    compass_deg: float           # recorded, magnetic
    true_latitude: float         # truth (the geotag where the set has no truth)
    true_longitude: float
    true_mag_deg: float
    east_m: float                # truth in the set's ENU frame
    north_m: float
    true_heading_deg: float      # true north
    area: str = ""


@dataclass
class GeoSet:
    root: Path
    split: str
    classes: list[str]
    datum: Datum
    declination_deg: float       # magnetic = true - declination (east positive)
    has_truth: bool
    samples: list[GeoSample]

    def __len__(self) -> int:
        return len(self.samples)

    def array(self, name: str) -> np.ndarray:
        return np.array([getattr(s, name) for s in self.samples], dtype=np.float64)


def _float(row: dict, key: str) -> float | None:
    v = row.get(key, "")
    return float(v) if v not in ("", None) else None


def load_geo_set(root, split: str = "test", classes: list[str] | None = None) -> GeoSet:
    """The images of ``split`` with their labelled boxes, geotags and (simulated) truth.
    Images without a geotag are left out, and counted in the error when all are."""
    root = Path(root)
    det = load_detection_set(root, split, classes)
    tags_file = root / "geotags.csv"
    if not tags_file.is_file():
        raise ValueError(_no_geotags(root, tags_file))
    with open(tags_file, newline="") as handle:
        rows = {Path(r["file"]).name: r for r in csv.DictReader(handle)}
    meta = json.loads((root / "dataset.json").read_text()) if (root / "dataset.json").is_file() else {}
    truth_columns = ("east_m", "north_m", "heading_true_deg", "heading_mag_deg", "true_latitude", "true_longitude")
    truth = bool(rows) and all(all(r.get(k, "") != "" for k in truth_columns) for r in rows.values())
    if "datum" in meta:
        d = meta["datum"]
        datum = Datum(float(d["lat_deg"]), float(d["lon_deg"]), float(d.get("alt_m", 0.0)))
    else:
        lats = [float(r["latitude"]) for r in rows.values() if r.get("latitude")]
        lons = [float(r["longitude"]) for r in rows.values() if r.get("longitude")]
        if not lats:
            raise ValueError(f"{tags_file}: no geotags")
        datum = Datum(float(np.mean(lats)), float(np.mean(lons)), 0.0)
    if "declination_deg" in meta:
        declination = float(meta["declination_deg"])
    elif truth:
        diffs = [wrap_180(float(r["heading_true_deg"]) - float(r["heading_mag_deg"])) for r in rows.values()]
        declination = float(np.median(diffs))
    else:
        declination = 0.0
    samples, missing = [], 0
    for s in det.samples:
        r = rows.get(s.image.name)
        if r is None or any(_float(r, k) is None for k in ("latitude", "longitude", "compass")):
            missing += 1
            continue
        lat, lon, comp = float(r["latitude"]), float(r["longitude"]), float(r["compass"])
        if truth:
            tlat, tlon = float(r["true_latitude"]), float(r["true_longitude"])
            e, n = float(r["east_m"]), float(r["north_m"])
            th, tm = float(r["heading_true_deg"]), float(r["heading_mag_deg"])
        else:
            tlat, tlon, tm = lat, lon, comp
            e, n = geodetic_to_local(lat, lon, datum)
            e, n = float(e), float(n)
            th = (comp + declination) % 360.0
        samples.append(GeoSample(s.image, s.boxes, s.labels, lat, lon, comp, tlat, tlon, tm, e, n, th,
                                 r.get("area", "")))
    if not samples:
        raise ValueError(f"{root}: none of the {len(det)} images of split {split!r} has a geotag")
    return GeoSet(root, split, det.classes, datum, declination, truth, samples)


def _no_geotags(root: Path, tags_file: Path) -> str:
    """The one-line error for a folder without geotags.csv; a merge of several worlds
    (``edge import merge``) says so, since it has no single street to localize in."""
    msg = f"{tags_file}: missing; a localization data set needs geotags.csv"
    try:
        meta = json.loads((root / "dataset.json").read_text())
    except (OSError, ValueError):
        return msg
    if isinstance(meta, dict) and meta.get("source") == "merged":
        worlds = ", ".join(str(s.get("folder")) for s in meta.get("sources") or [] if isinstance(s, dict))
        msg += (f" ({root} merges several worlds with edge import merge: {worlds}; it has no single street, so it "
                "trains detectors only: give one world's data set)")
    return msg


def enu_to_latlon(east_m, north_m, datum: Datum):
    """Latitude, longitude (degrees) of ENU points on the datum's height."""
    lat, lon = local_to_geodetic(np.asarray(east_m), np.asarray(north_m), datum)
    return lat, lon


def heading_from_sincos(s, c):
    """Degrees clockwise from north in [0, 360) from (sin, cos) of the heading."""
    return np.degrees(np.arctan2(s, c)) % 360.0
