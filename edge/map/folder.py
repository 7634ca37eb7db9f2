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
import math
from dataclasses import dataclass
from pathlib import Path

from ..detection.manifest import sha256_file
from ..geodesy import Datum
from .footprint import Footprint

MAP_FORMAT = "edge-map/1"
MANIFEST = "map.json"
REQUIRED_FILES = ("place_db", "landmarks", "footprint")
CAMERA_KEYS = ("fx", "fy", "cx", "cy", "width", "height")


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
        root = Path(path)
        man_path = root / MANIFEST
        if not man_path.is_file():
            raise MapError(f"{root}: not a map (no {MANIFEST}; build one with `edge map build`)")
        try:
            man = json.loads(man_path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise MapError(f"{man_path}: not JSON ({exc})") from None
        if not isinstance(man, dict) or man.get("format") != MAP_FORMAT:
            raise MapError(f"{man_path}: format {man.get('format') if isinstance(man, dict) else None!r}, "
                           f"expected {MAP_FORMAT!r}")
        files = man.get("files")
        if not isinstance(files, dict) or any(k not in files for k in REQUIRED_FILES):
            raise MapError(f"{man_path}: 'files' must name {', '.join(REQUIRED_FILES)}")
        for key, entry in files.items():
            f = root / str(entry.get("file", ""))
            if not f.is_file():
                raise MapError(f"{root}: the map's {key} file {entry.get('file')!r} is missing")
            digest = sha256_file(f)
            if digest != entry.get("sha256"):
                raise MapError(f"{f}: sha256 {digest[:12]}... is not the manifest's "
                               f"{str(entry.get('sha256'))[:12]}... (changed after the map was built)")
        try:
            d = man["datum"]
            datum = Datum(float(d["lat_deg"]), float(d["lon_deg"]), float(d.get("alt_m", 0.0)))
            decl = float(man["declination_deg"])
            cam = {k: float(man["camera"][k]) for k in CAMERA_KEYS}
            footprint = Footprint.from_json(json.loads((root / files["footprint"]["file"]).read_text()))
        except (KeyError, TypeError, ValueError, json.JSONDecodeError) as exc:
            raise MapError(f"{man_path}: {exc.__class__.__name__}: {exc}") from None
        if not math.isfinite(decl) or abs(decl) > 60:
            raise MapError(f"{man_path}: declination {decl} deg is not plausible")
        if cam["fx"] <= 0 or cam["fy"] <= 0 or cam["width"] <= 0 or cam["height"] <= 0:
            raise MapError(f"{man_path}: camera {cam} is not a camera")
        cam["width"], cam["height"] = int(cam["width"]), int(cam["height"])
        return cls(root, man, datum, decl, {**man["camera"], **cam}, footprint)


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
