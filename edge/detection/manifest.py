"""The model manifest (``models/manifest.json``): what each shipped model is, how it was made,
what it measured, and its SHA-256, which is checked before a model is loaded."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

MANIFEST = "manifest.json"


class ModelIntegrityError(ValueError):
    """A model file is not the one its manifest describes."""


def sha256_file(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def manifest_path_for(model_path) -> Path:
    return Path(model_path).resolve().parent / MANIFEST


class ManifestError(ValueError):
    """A manifest (``models/manifest.json``, a map's ``map.json``) that is valid JSON but not a
    manifest; the message names the file and the key."""


HEX = frozenset("0123456789abcdef")
# the optional fields of an entry and their JSON types (what the loaders read)
ENTRY_TYPES = {"name": str, "task": str, "precision": str, "format": str, "preset": str, "opset": int,
               "input": dict, "normalisation": dict, "classes": list, "postprocess": dict, "calibration": dict,
               "outputs": dict, "metrics": dict, "training": dict, "architecture": dict}


def _kind(value) -> str:
    return {dict: "an object", list: "a list", str: "a string", bool: "true/false", type(None): "null"}.get(
        type(value), "a number")


def whole_number(value) -> bool:
    """An integer in JSON (never a boolean)."""
    return isinstance(value, int) and not isinstance(value, bool)


def check_file_entry(entry, where: str) -> dict:
    """A ``{"file", "sha256", "bytes"}`` entry (of a model or of a map file), checked for shape:
    ``file`` a plain file name, ``sha256`` 64 lowercase hex digits, ``bytes`` (optional) a size
    of at least 0. Raises :class:`ManifestError` naming ``where`` and the key."""
    if not isinstance(entry, dict):
        raise ManifestError(f"{where}: expected an object, not {_kind(entry)}")
    name = entry.get("file")
    if not isinstance(name, str) or not name or name in (".", "..") or "/" in name or "\\" in name \
            or "\0" in name:
        raise ManifestError(f"{where}.file: expected a plain file name, not {name!r}")
    digest = entry.get("sha256")
    if not isinstance(digest, str) or len(digest) != 64 or not set(digest) <= HEX:
        raise ManifestError(f"{where}.sha256: expected 64 lowercase hex digits, not {str(digest)[:80]!r}")
    if "bytes" in entry and not (whole_number(entry["bytes"]) and entry["bytes"] >= 0):
        raise ManifestError(f"{where}.bytes: expected a size of at least 0, not {entry['bytes']!r}")
    return entry


def check_file_matches(path: Path, entry: dict, whose: str, error: type[Exception]) -> None:
    """``path`` against its checked entry: its SHA-256, then its size where the entry states one;
    ``error(message)`` on a mismatch."""
    digest = sha256_file(path)
    if digest != entry["sha256"]:
        raise error(f"{path}: sha256 {digest[:12]}... does not match {whose} {entry['sha256'][:12]}...; "
                    "refusing to load it")
    size = path.stat().st_size
    if "bytes" in entry and entry["bytes"] != size:
        raise error(f"{path}: {size} bytes, {whose} bytes say {entry['bytes']}; refusing to load it")


def _check_entry(entry, where: str) -> None:
    check_file_entry(entry, where)
    for key, kind in ENTRY_TYPES.items():
        if key in entry and not (isinstance(entry[key], kind) and (kind is not int or whole_number(entry[key]))):
            raise ManifestError(f"{where}.{key}: expected {_kind(kind())}, not {_kind(entry[key])}")
    spec = entry.get("input", {})
    for key in ("width", "height"):
        if key in spec and not (whole_number(spec[key]) and 0 < spec[key] <= 100_000):
            raise ManifestError(f"{where}.input.{key}: expected a positive whole number of pixels, not {spec[key]!r}")
    if not all(isinstance(c, str) for c in entry.get("classes", [])):
        raise ManifestError(f"{where}.classes: expected a list of class names")


def validate_manifest(data, path) -> dict:
    """``data`` (parsed JSON) checked as a model manifest: an object whose ``models`` is a list of
    entries, each a :func:`check_file_entry` with its optional fields of the right types
    (:data:`ENTRY_TYPES`), no file listed twice."""
    if not isinstance(data, dict):
        raise ManifestError(f"{path}: expected a JSON object with a list 'models', not {_kind(data)}")
    models = data.get("models")
    if not isinstance(models, list):
        raise ManifestError(f"{path}: models: expected a list of entries, not {_kind(models)}")
    seen: set[str] = set()
    for i, entry in enumerate(models):
        _check_entry(entry, f"{path}: models[{i}]")
        if entry["file"] in seen:
            raise ManifestError(f"{path}: models[{i}].file: {entry['file']!r} is listed twice")
        seen.add(entry["file"])
    return data


def load_manifest(path) -> dict:
    """The manifest at ``path``, validated (:func:`validate_manifest`); an absent file is an empty
    manifest. Raises :class:`ManifestError` on anything else that is not a manifest."""
    path = Path(path)
    if not path.is_file():
        return {"models": []}
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ManifestError(f"{path}: not a JSON manifest ({exc})") from None
    return validate_manifest(data, path)


def entry_for(model_path, manifest: dict | None = None) -> dict:
    """The manifest entry of a model file (matched by file name), checked against the file's
    size (where the entry states it) and SHA-256. Raises ModelIntegrityError on a mismatch,
    ManifestError on a malformed manifest, ValueError when it is not listed."""
    model_path = Path(model_path)
    if not model_path.is_file():
        raise FileNotFoundError(f"{model_path}: no such model file")
    if manifest is not None:
        validate_manifest(manifest, "the manifest given")
    else:
        manifest = load_manifest(manifest_path_for(model_path))
    for entry in manifest["models"]:
        if entry["file"] == model_path.name:
            check_file_matches(model_path, entry, "the manifest's", ModelIntegrityError)
            return entry
    raise ValueError(f"{model_path}: not listed in {manifest_path_for(model_path)}")


def upsert_entry(manifest_file, entry: dict) -> None:
    """Adds or replaces (by file name) an entry, keeping the file sorted by name."""
    manifest_file = Path(manifest_file)
    data = load_manifest(manifest_file)
    check_file_entry(entry, f"{manifest_file}: the new entry")
    models = [m for m in data["models"] if m["file"] != entry["file"]]
    models.append(entry)
    data["models"] = sorted(models, key=lambda m: m["file"])
    tmp = manifest_file.with_suffix(".tmp")
    tmp.write_text(json.dumps(data, indent=1) + "\n")
    tmp.replace(manifest_file)
