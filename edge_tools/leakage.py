"""Training-image content hashes: no evaluation scores a model on an image it was trained on.

A trained model ships a sidecar, ``models/train-images/<name>.sha256``: the SHA-256 of the file
bytes of every image it was trained on, sorted hex, one per line, after one ``#`` header line
naming the data set and the count (about 65 bytes an image). Its manifest entry names it as
``training.train_images_sha256`` (a path relative to the manifest's folder). An evaluation
drops every image whose hash is in the sidecar, whatever its name or folder, and says how many.

What a command calls:

* training: :func:`record_training_images` (write the sidecar; put its return value in the
  entry's ``training`` as :data:`FIELD`), or for models already shipped
  :func:`ship_training_hashes` (write the sidecar and name it in their manifest entries);
* evaluation: :func:`refuse_training_images` (kept items, refused count, one message), or the
  parts :func:`training_hashes_for` and :func:`drop_leaked`.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

from edge.detection.manifest import sha256_file

FIELD = "train_images_sha256"          # the key in a manifest entry's "training"
FOLDER = "train-images"                # beside the manifest
HEX = frozenset("0123456789abcdef")


def image_sha256(path) -> str:
    """SHA-256 (64 lowercase hex digits) of an image file's bytes."""
    return sha256_file(path)


def _path_of(item) -> Path:
    """An item's image file: a path, or anything with ``.image`` (a detection Sample)."""
    return Path(getattr(item, "image", item))


def write_training_hashes(paths: Iterable, out_file, dataset: str = "") -> Path:
    """Writes the sidecar of the images at ``paths`` (paths or Samples) to ``out_file``: a header
    line ``# sha256 of the file bytes of N training images of DATASET (D distinct)``, then the
    distinct hashes sorted, one per line. Returns ``out_file``."""
    items = list(paths)
    if not items:
        raise ValueError(f"{out_file}: no training images to record")
    hashes = sorted({image_sha256(_path_of(p)) for p in items})
    out_file = Path(out_file)
    out_file.parent.mkdir(parents=True, exist_ok=True)
    header = f"# sha256 of the file bytes of {len(items)} training images of {dataset or 'unnamed data'}" \
             f" ({len(hashes)} distinct)\n"
    tmp = out_file.with_name(out_file.name + ".tmp")
    tmp.write_text(header + "".join(f"{h}\n" for h in hashes))
    tmp.replace(out_file)
    return out_file


def load_training_hashes(file) -> frozenset[str]:
    """The hashes of a sidecar (``#`` lines and blank lines skipped). Raises ValueError naming
    the file and line on anything that is not 64 lowercase hex digits, OSError when unreadable."""
    out = set()
    for i, line in enumerate(Path(file).read_text().splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        if len(line) != 64 or not set(line) <= HEX:
            raise ValueError(f"{file}:{i}: not a SHA-256 (64 lowercase hex digits): {line[:80]!r}")
        out.add(line)
    return frozenset(out)


def drop_leaked(items: Iterable, hashes) -> tuple[list, list[str]]:
    """(the items whose image's content hash is not in ``hashes``, the file names of the others).
    ``items`` are image paths or Samples (anything with ``.image``), kept in order."""
    kept, refused = [], []
    for item in items:
        path = _path_of(item)
        (refused.append(path.name) if image_sha256(path) in hashes else kept.append(item))
    return kept, refused


def sidecar_path(models_dir, name: str) -> tuple[Path, str]:
    """(the sidecar file of model ``name`` in ``models_dir``, its path relative to it as the
    manifest names it: ``train-images/<name>.sha256``)."""
    if not name or "/" in name or "\\" in name or name in (".", ".."):
        raise ValueError(f"{name!r}: not a plain model name")
    rel = f"{FOLDER}/{name}.sha256"
    return Path(models_dir) / rel, rel


def record_training_images(models_dir, name: str, paths: Iterable, dataset: str = "") -> str:
    """Writes ``models_dir/train-images/<name>.sha256`` for the images a model was trained on and
    returns what its manifest entry's ``training`` names under :data:`FIELD`."""
    path, rel = sidecar_path(models_dir, name)
    write_training_hashes(paths, path, dataset)
    return rel


def ship_training_hashes(models_dir, name: str, files: Iterable[str], paths: Iterable, dataset: str = "") -> str:
    """For models already in ``models_dir/manifest.json``: writes the sidecar ``name`` of the
    images at ``paths`` and sets ``training.train_images_sha256`` in the entries of ``files``
    (model file names, e.g. both precisions of one model). Returns the sidecar's relative path.
    Raises ValueError where a file is not listed (before anything is written)."""
    from edge.detection.manifest import MANIFEST, load_manifest, upsert_entry

    manifest = Path(models_dir) / MANIFEST
    listed = {m["file"]: m for m in load_manifest(manifest)["models"]}
    files = list(files)
    missing = [f for f in files if f not in listed]
    if missing:
        raise ValueError(f"{manifest}: {', '.join(missing)} not listed")
    rel = record_training_images(models_dir, name, paths, dataset)
    for f in files:
        current = {m["file"]: m for m in load_manifest(manifest)["models"]}.get(f)   # re-read: others write too
        if current is None:
            raise ValueError(f"{manifest}: {f} is no longer listed")
        entry = dict(current)
        entry["training"] = {**(entry.get("training") or {}), FIELD: rel}
        upsert_entry(manifest, entry)
    return rel


def training_hashes_for(model_path, entry: dict) -> frozenset[str] | None:
    """The training-image hashes a model's manifest entry names (relative to the model's folder,
    where its manifest is); None where the entry names none. A named sidecar that is missing or
    lies outside that folder is an error (FileNotFoundError, ValueError), not a None."""
    rel = (entry.get("training") or {}).get(FIELD)
    if not rel:
        return None
    if not isinstance(rel, str):
        raise ValueError(f"{Path(model_path).name}: training.{FIELD} in its manifest is not a path")
    base = Path(model_path).resolve().parent
    path = (base / rel).resolve()
    if os.path.commonpath([base, path]) != str(base):
        raise ValueError(f"{Path(model_path).name}: training.{FIELD} {rel!r} lies outside {base}")
    if not path.is_file():
        raise FileNotFoundError(f"{path}: the training-image hashes of {Path(model_path).name} are missing, "
                                "so leakage cannot be checked")
    return load_training_hashes(path)


def refuse_training_images(items: list, model_path, entry: dict) -> tuple[list, int | None, str]:
    """The evaluation rule: (kept items, refused count, a one-line message for stderr).

    Every item (image path or Sample) whose content hash is in the model's sidecar is refused.
    A model without a sidecar keeps everything, count None, and the message warns that leakage
    cannot be checked. Raises ValueError when every item is refused (nothing left to evaluate)."""
    name = Path(model_path).name
    return _refuse(items, {name: training_hashes_for(model_path, entry)}, "the model's", name,
                   f"{name} names no training-image hashes")


def refuse_suite_training_images(items: list, models_dir, files: Iterable[str]) -> tuple[list, int | None, str]:
    """:func:`refuse_training_images` for several models at once (a localization suite's
    members, by file name in ``models_dir``): an image in any member's training split is
    refused. The count is None, with a warning, when no member names its hashes; members that
    name none are listed in the message."""
    from edge.detection.manifest import MANIFEST, load_manifest

    entries = {m["file"]: m for m in load_manifest(Path(models_dir) / MANIFEST)["models"]}
    named = {f: training_hashes_for(Path(models_dir) / f, entries.get(f, {})) for f in files}
    return _refuse(items, named, "a member model's", "the suite's models",
                   "no member model names training-image hashes")


def _refuse(items: list, named: dict[str, frozenset[str] | None], whose: str, what: str,
            none_named: str) -> tuple[list, int | None, str]:
    """The rule for the union of the hashes ``named`` (model file -> its hashes, None where it
    names none); ``none_named`` starts the warning when none names any."""
    unchecked = [f for f, h in named.items() if h is None]
    if len(unchecked) == len(named):
        return list(items), None, (f"warning: {none_named} (training.{FIELD} in its manifest): leakage cannot "
                                   "be checked")
    hashes = frozenset().union(*(h for h in named.values() if h is not None))
    kept, refused = drop_leaked(items, hashes)
    if items and not kept:
        raise ValueError(f"all {len(items)} images are in the training split of {what} (by content hash): "
                         "nothing left to evaluate")
    return kept, len(refused), (f"refused {len(refused)} of {len(items)} images found in {whose} training split "
                                "(by content hash)" + (f"; not checkable: {', '.join(unchecked)}" if unchecked else ""))
