"""Detection data sets on disk: the simulator's (COCO ``annotations.json`` + ``splits/``) and
Pascal VOC folders (``annotations/*.xml`` + ``images/``, as ../shared/data/road-signs).

Boxes are ``(x1, y1, x2, y2)`` in the image's own pixels (continuous coordinates); labels are
1..K indices into ``classes`` (0 is background)."""

from __future__ import annotations

import hashlib
import json
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..importers.dataset import read_coco, read_voc

SPLITS = ("train", "test", "all")


@dataclass
class Sample:
    image: Path
    boxes: np.ndarray          # (n, 4) float32, x1 y1 x2 y2 px
    labels: np.ndarray         # (n,) int64, 1..K


@dataclass
class DetectionSet:
    root: Path
    kind: str                  # "sim" or "voc"
    split: str
    classes: list[str]
    samples: list[Sample] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.samples)

    def boxes_per_class(self) -> dict[str, int]:
        counts = Counter(int(v) for s in self.samples for v in s.labels)
        return {c: counts.get(i + 1, 0) for i, c in enumerate(self.classes)}


def hash_split(name: str, test_fraction: float = 0.2) -> str:
    """'test' or 'train' for an image file name, from its SHA-1: stable across machines and
    independent of which other files are present."""
    h = int(hashlib.sha1(Path(name).stem.encode()).hexdigest()[:8], 16) / 0xFFFFFFFF
    return "test" if h < test_fraction else "train"


def _xyxy(box_xywh) -> list[float]:
    x, y, w, h = box_xywh
    return [x, y, x + w, y + h]


def load_detection_set(root, split: str = "test", classes: list[str] | None = None,
                       split_file=None) -> DetectionSet:
    """Reads a data set folder. ``classes`` fixes the label order (a model's); by default the
    simulator's order, or for VOC the classes by decreasing count. The split comes from
    ``split_file`` (JSON ``{"train": [names], "test": [names]}``) whenever one is given, for
    either layout; else from ``splits/<split>.txt`` in the folder, else :func:`hash_split` (a
    fifth for test)."""
    root = Path(root)
    if split not in SPLITS:
        raise ValueError(f"split must be one of {SPLITS}, not {split!r}")
    if (root / "annotations.json").is_file():
        kind, boxes = "sim", read_coco(root / "annotations.json")
        names = _split_names(root, split, split_file, list(boxes)) if split != "all" else sorted(boxes)
        default_classes = [c["name"] for c in json.loads((root / "annotations.json").read_text())["categories"]]
        image_dir = root / "images"
    elif (root / "annotations").is_dir():
        kind, boxes = "voc", read_voc(root / "annotations")
        image_dir = root / "images" if (root / "images").is_dir() else root
        counts = Counter(c for items in boxes.values() for c, _ in items)
        default_classes = [c for c, _ in sorted(counts.items(), key=lambda kv: (-kv[1], kv[0]))]
        names = sorted(boxes) if split == "all" else _split_names(root, split, split_file, list(boxes))
    else:
        raise ValueError(f"{root}: not a detection data set (no annotations.json, no annotations/ of VOC XML)")
    classes = list(classes) if classes is not None else default_classes
    index = {c: i + 1 for i, c in enumerate(classes)}
    ds = DetectionSet(root, kind, split, classes)
    for name in names:
        items = [(c, b) for c, b in boxes.get(name, []) if c in index]
        path = image_dir / name
        if not path.is_file():
            raise FileNotFoundError(f"{path}: listed in the annotations but missing")
        ds.samples.append(Sample(
            path,
            np.array([_xyxy(b) for _, b in items], dtype=np.float32).reshape(-1, 4),
            np.array([index[c] for c, _ in items], dtype=np.int64)))
    if not ds.samples:
        raise ValueError(f"{root}: no images in split {split!r}")
    return ds


def has_own_splits(root) -> bool:
    """Whether a data set folder defines its own train/test split (``splits/*.txt``)."""
    return (Path(root) / "splits" / "train.txt").is_file() or (Path(root) / "splits" / "test.txt").is_file()


def _split_names(root: Path, split: str, split_file, names: list[str]) -> list[str]:
    """The image names of ``split``: an explicit ``split_file`` always wins over the folder's own
    ``splits/*.txt`` (an imported copy has a random one of its own)."""
    if split_file is not None:
        listed = json.loads(Path(split_file).read_text())
        if not isinstance(listed, dict) or not isinstance(listed.get(split), list) or \
                not all(isinstance(n, str) and n for n in listed[split]):
            raise ValueError(f"{split_file}: not a split file (expected JSON with a list {split!r} of image "
                             "names, each a non-empty string)")
        return [Path(n).name for n in listed[split]]
    txt = root / "splits" / f"{split}.txt"
    if txt.is_file():
        return [Path(line.strip()).name for line in txt.read_text().splitlines() if line.strip()]
    return sorted(n for n in names if hash_split(n) == split)
