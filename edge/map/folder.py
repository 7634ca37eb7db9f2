"""The map folder: ``map.json`` (the manifest) beside the files it names, each with its SHA-256,
checked before use, as the models are.

``map.json``::

    {"format": "edge-map/1", "name": ..., "datum": {lat_deg, lon_deg, alt_m},
     "declination_deg": ..., "camera": {fx, fy, cx, cy, width, height, ...},
     "files": {"place_db": {"file", "sha256", "bytes"}, "landmarks": {...}, "footprint": {...}, ...},
     "built": {command, sessions, commit, machine, date}, "stats": {...}}

Frames: ENU metres of the map's datum; headings true, degrees clockwise from north; the
declination (degrees, east positive) turns the compass's magnetic headings to true.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from ..detection.manifest import ManifestError, check_file_entry, check_file_matches, sha256_file
from ..geodesy import Datum
from .footprint import Footprint

MAP_FORMAT = "edge-map/1"
MANIFEST = "map.json"
REQUIRED_FILES = ("place_db", "landmarks", "footprint")
CAMERA_KEYS = ("fx", "fy", "cx", "cy", "width", "height")
# each camera key's allowed values (pixels): focal lengths and sizes positive, the centre finite
CAMERA_RANGES = (("fx", 1e-3, 1e6), ("fy", 1e-3, 1e6), ("cx", -1e6, 1e6), ("cy", -1e6, 1e6),
                 ("width", 1, 100_000), ("height", 1, 100_000))


class MapError(ValueError):
    """A folder that is not a usable map (missing, malformed or tampered)."""


@dataclass
class MapFolder:
    root: Path
    manifest: dict
    datum: Datum
    declination_deg: float
    camera: dict
    footprint: Footprint

    @property
    def name(self) -> str:
        return str(self.manifest.get("name") or self.root.name)

    def file(self, key: str) -> Path:
        return self.root / self.manifest["files"][key]["file"]

    @classmethod
    def load(cls, path) -> MapFolder:
        """The map in folder ``path``, its manifest checked key by key and each file against its
        SHA-256 (and size); :class:`MapError` names the file and the key of what is wrong."""
        root = Path(path)
        man_path = root / MANIFEST
        if not man_path.is_file():
            raise MapError(f"{root}: not a map (no {MANIFEST}; build one with `edge map build`)")
        try:
            man = json.loads(man_path.read_text())
        except (OSError, UnicodeDecodeError, ValueError) as exc:
            raise MapError(f"{man_path}: not JSON ({exc})") from None
        if not isinstance(man, dict) or man.get("format") != MAP_FORMAT:
            raise MapError(f"{man_path}: format {man.get('format') if isinstance(man, dict) else None!r}, "
                           f"expected {MAP_FORMAT!r}")
        datum, decl, cam = _check_manifest(man, man_path)
        for key, entry in man["files"].items():
            f = root / entry["file"]
            if not f.is_file():
                raise MapError(f"{root}: the map's {key} file {entry['file']!r} is missing")
            check_file_matches(f, entry, "the map's", MapError)
        footprint_file = root / man["files"]["footprint"]["file"]
        try:
            footprint = Footprint.from_json(json.loads(footprint_file.read_text()))
        except (OSError, UnicodeDecodeError, KeyError, TypeError, ValueError) as exc:
            raise MapError(f"{footprint_file}: not a footprint ({exc.__class__.__name__}: {exc})") from None
        return cls(root, man, datum, decl, {**man["camera"], **cam}, footprint)


def map_holds(path, key: str) -> bool:
    """Whether the map in folder ``path`` (empty: none) names a ``key`` file in its manifest; False
    where there is no readable manifest (:meth:`MapFolder.load` then says what is wrong)."""
    if not path:
        return False
    try:
        man = json.loads((Path(path) / MANIFEST).read_text())
    except (OSError, UnicodeDecodeError, ValueError):
        return False
    return isinstance(man, dict) and isinstance(man.get("files"), dict) and key in man["files"]


def _number(value, where: str, lo: float, hi: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not lo <= value <= hi:
        raise MapError(f"{where}: expected a number from {lo:g} to {hi:g}, not {value!r}")
    return float(value)


def _check_manifest(man: dict, man_path: Path) -> tuple[Datum, float, dict]:
    """The datum, declination (deg) and camera of a map manifest, every key checked."""
    files = man.get("files")
    if not isinstance(files, dict) or any(k not in files for k in REQUIRED_FILES):
        raise MapError(f"{man_path}: files: must be an object naming {', '.join(REQUIRED_FILES)}")
    for key, entry in files.items():
        try:
            check_file_entry(entry, f"{man_path}: files.{key}")
        except ManifestError as exc:
            raise MapError(str(exc)) from None
    for key in ("datum", "declination_deg", "camera"):
        if key not in man:
            raise MapError(f"{man_path}: {key}: missing")
    for key, kind, required in (("datum", dict, True), ("camera", dict, True), ("stats", dict, False),
                                ("built", dict, False), ("name", str, False)):
        if (required or man.get(key) is not None) and key in man and not isinstance(man[key], kind):
            raise MapError(f"{man_path}: {key}: expected {'an object' if kind is dict else 'a string'}, "
                           f"not {type(man[key]).__name__}")
    d = man["datum"]
    datum = Datum(_number(d.get("lat_deg"), f"{man_path}: datum.lat_deg", -90, 90),
                  _number(d.get("lon_deg"), f"{man_path}: datum.lon_deg", -180, 180),
                  _number(d.get("alt_m", 0.0), f"{man_path}: datum.alt_m", -1000, 10000))
    decl = _number(man["declination_deg"], f"{man_path}: declination_deg", -60, 60)
    cam = {k: _number(man["camera"].get(k), f"{man_path}: camera.{k}", lo, hi) for k, lo, hi in CAMERA_RANGES}
    for k in ("width", "height"):
        if cam[k] != int(cam[k]):
            raise MapError(f"{man_path}: camera.{k}: expected whole pixels, not {cam[k]}")
        cam[k] = int(cam[k])
    stats = man.get("stats") or {}
    if "georegistration_sigma_m" in stats:
        _number(stats["georegistration_sigma_m"], f"{man_path}: stats.georegistration_sigma_m", 0, 1000)
    return datum, decl, cam


def file_entry(path) -> dict:
    p = Path(path)
    return {"file": p.name, "sha256": sha256_file(p), "bytes": p.stat().st_size}


def write_manifest(root, *, name: str, datum: Datum, declination_deg: float, camera: dict, files: dict,
                   built: dict, stats: dict) -> Path:
    """``files``: key -> path inside ``root``; each gets its SHA-256 and size."""
    root = Path(root)
    man = {"format": MAP_FORMAT, "name": name, "datum": datum.__dict__, "declination_deg": declination_deg,
           "frame": "ENU metres of the datum; headings true, degrees clockwise from north",
           "camera": camera, "files": {k: file_entry(root / Path(p).name) for k, p in files.items()},
           "built": built, "stats": stats}
    out = root / MANIFEST
    out.write_text(json.dumps(man, indent=1) + "\n")
    return out
