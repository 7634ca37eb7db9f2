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


def load_manifest(path) -> dict:
    path = Path(path)
    if not path.is_file():
        return {"models": []}
    data = json.loads(path.read_text())
    if not isinstance(data.get("models"), list):
        raise ValueError(f"{path}: a manifest has a list 'models'")
    return data


def entry_for(model_path, manifest: dict | None = None) -> dict:
    """The manifest entry of a model file (matched by file name), checked against the file's
    SHA-256. Raises ModelIntegrityError on a mismatch, ValueError when it is not listed."""
    model_path = Path(model_path)
    if not model_path.is_file():
        raise FileNotFoundError(f"{model_path}: no such model file")
    manifest = manifest if manifest is not None else load_manifest(manifest_path_for(model_path))
    for entry in manifest["models"]:
        if entry.get("file") == model_path.name:
            digest = sha256_file(model_path)
            if digest != entry.get("sha256"):
                raise ModelIntegrityError(f"{model_path}: sha256 {digest[:12]}... does not match the manifest's "
                                          f"{str(entry.get('sha256'))[:12]}...; refusing to load it")
            return entry
    raise ValueError(f"{model_path}: not listed in {manifest_path_for(model_path)}")


def upsert_entry(manifest_file, entry: dict) -> None:
    """Adds or replaces (by file name) an entry, keeping the file sorted by name."""
    manifest_file = Path(manifest_file)
    data = load_manifest(manifest_file)
    models = [m for m in data["models"] if m.get("file") != entry["file"]]
    models.append(entry)
    data["models"] = sorted(models, key=lambda m: m["file"])
    tmp = manifest_file.with_suffix(".tmp")
    tmp.write_text(json.dumps(data, indent=1) + "\n")
    tmp.replace(manifest_file)
