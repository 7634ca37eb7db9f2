"""Writes the training-image hashes (``models/train-images/<name>.sha256``) of the detectors
already shipped and names them in their manifest entries (``training.train_images_sha256``), so
that ``edge eval detector`` refuses their training images. New detectors get theirs from
``edge train detector``.

    .venv/bin/python scripts/record_training_hashes.py [--models models] [NAME ...]

NAME is a detector (``edge-sim``, ``paper-sim``, ``edge-road-signs``) or a localizer of the
simulated set (``ffnn-sim``, ``edge-cnn-sim``, ``place-db-sim``); default all six. The
training images are rebuilt from each entry's ``training``: its data set, its split file, and the
``--limit`` of its command (the first N training images), and must number ``train_images``; a
data set that is absent or incomplete (still being rendered) is a one-line error.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from edge.detection.manifest import MANIFEST, load_manifest  # noqa: E402
from edge_tools.detection.datasets import load_detection_set  # noqa: E402
from edge_tools.leakage import ship_training_hashes  # noqa: E402
from edge_tools.paths import shared_data_dir  # noqa: E402

DETECTORS = ("edge-sim", "paper-sim", "edge-road-signs")
LOCALIZERS = {"ffnn-sim": ["ffnn-sim.fp32.onnx", "ffnn-sim.int8.onnx"],        # model name: its files
              "edge-cnn-sim": ["edge-cnn-sim.fp32.onnx", "edge-cnn-sim.int8.onnx"],
              "place-db-sim": ["place-db-sim.npz"]}


def data_dir(data: str) -> Path:
    """A ``training.data`` path as the manifest states it (relative to the project root); the
    shared recordings are found at $EDGE_SHARED_DATA."""
    parts = Path(data).parts
    if parts[:3] == ("..", "shared", "data"):
        return shared_data_dir().joinpath(*parts[3:])
    return ROOT / data


def check_complete(root: Path) -> None:
    """A simulated data set is complete: its annotations list every image and the split exists."""
    coco = root / "annotations.json"
    if not coco.is_file():
        return                                            # VOC: nothing rendered
    listed = len(json.loads(coco.read_text())["images"])
    found = sum(1 for _ in (root / "images").iterdir()) if (root / "images").is_dir() else 0
    if found != listed or not (root / "splits" / "train.txt").is_file():
        raise ValueError(f"{root}: incomplete ({found} of {listed} images, splits/train.txt "
                         f"{'present' if (root / 'splits' / 'train.txt').is_file() else 'missing'}); "
                         "wait for the rendering to finish")


def training_images(training: dict) -> tuple[Path, list[Path]]:
    """(the data set folder, the images a detector was trained on) from its entry's ``training``."""
    root = data_dir(training["data"])
    if not root.is_dir():
        raise FileNotFoundError(f"{root}: the data set of {training['command']!r} is absent")
    check_complete(root)
    split_file = ROOT / training["split_file"] if training.get("split_file") else None
    samples = load_detection_set(root, "train", split_file=split_file).samples
    argv = shlex.split(training.get("command", ""))
    limit = int(argv[argv.index("--limit") + 1]) if "--limit" in argv else 0
    samples = samples[:limit] if limit else samples
    if len(samples) != training.get("train_images"):
        raise ValueError(f"{root}: {len(samples)} training images, the manifest says "
                         f"{training.get('train_images')}; not recording")
    return root, [s.image for s in samples]


def record(models: Path, name: str) -> str:
    files = [f"detector-{name}.{p}.onnx" for p in ("fp32", "int8")]
    entries = {m["file"]: m for m in load_manifest(models / MANIFEST)["models"]}
    shipped = [f for f in files if f in entries]
    if not shipped:
        raise ValueError(f"{models / MANIFEST}: no detector {name!r}")
    trainings = [entries[f].get("training") or {} for f in shipped]
    if any(t.get("command") != trainings[0].get("command") for t in trainings):
        raise ValueError(f"{name}: its fp32 and int8 entries were trained by different commands")
    root, paths = training_images(trainings[0])
    rel = ship_training_hashes(models, f"detector-{name}", shipped, paths, trainings[0]["data"])
    return f"{name}: {len(paths)} training images of {root} -> {models / rel} (in {', '.join(shipped)})"


def record_localizer(models: Path, name: str) -> str:
    """A localizer of the simulated set: every training image (the edge CNN: those left after
    its validation band)."""
    from edge_tools.localization.dataset import load_geo_set

    files = LOCALIZERS[name]
    entries = {m["file"]: m for m in load_manifest(models / MANIFEST)["models"]}
    training = (entries.get(files[0]) or {}).get("training") or {}
    if not training:
        raise ValueError(f"{models / MANIFEST}: no localizer {name!r}")
    root = data_dir(training["data"])
    if not root.is_dir():
        raise FileNotFoundError(f"{root}: the data set of {training['command']!r} is absent")
    check_complete(root)
    samples = load_geo_set(root, "train").samples
    if name.startswith("edge-cnn"):
        from edge_train.localization.edge_cnn import split_train_val
        samples = split_train_val(samples, training["val_fraction"])[0]
    if training.get("train_images") not in (None, len(samples)):
        raise ValueError(f"{root}: {len(samples)} training images, the manifest says "
                         f"{training['train_images']}; not recording")
    rel = ship_training_hashes(models, name, files, [s.image for s in samples], training["data"])
    return f"{name}: {len(samples)} training images of {root} -> {models / rel} (in {', '.join(files)})"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("names", nargs="*", metavar="NAME",
                    help=f"detectors or localizers (default {' '.join(DETECTORS + tuple(LOCALIZERS))})")
    ap.add_argument("--models", default=str(ROOT / "models"), help="the models folder (default models/)")
    args = ap.parse_args(argv)
    failed = 0
    for name in args.names or DETECTORS + tuple(LOCALIZERS):
        try:
            print(record_localizer(Path(args.models), name) if name in LOCALIZERS else record(Path(args.models), name))
        except (OSError, ValueError) as exc:
            print(f"record_training_hashes: error: {exc}", file=sys.stderr)
            failed += 1
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
