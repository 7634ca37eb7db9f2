"""Several simulated (COCO) detection data sets -> one: a detector trained across worlds.

Each source is a folder as ``edge simulate dataset`` writes it (``annotations.json``,
``images/``, ``splits/``, ``dataset.json``). The merge holds every source image under
``images/<source folder name>-<original name>`` (hard-linked where the file system allows,
else copied), one ``annotations.json`` with fresh image and annotation ids, ``splits/train.txt``
and ``splits/test.txt`` as the union of each source's own split, and a ``dataset.json``
naming the sources and the totals.

It writes no ``geotags.csv`` and no ``landmarks.json``: several worlds have no single street,
so the localizers refuse the merge (:func:`edge_tools.localization.dataset.load_geo_set`).

Hard links share the bytes with the source: a source regenerated in place changes the merged
images as well, so merge again after regenerating.
"""

from __future__ import annotations

import json
import os
import shutil
from collections import Counter
from pathlib import Path

from .datasets import _split_names

MERGED_SOURCE = "merged"
"""``dataset.json``'s ``source`` for a merged set."""
WRITES = ("images", "splits", "annotations.json", "dataset.json", "geotags.csv", "landmarks.json")
"""What ``--force`` removes from an existing output folder before writing (a stale
``geotags.csv`` or ``landmarks.json`` would make the merge look like one street)."""


class _Source:
    """One source folder, read and checked before anything is written."""

    def __init__(self, root: Path):
        self.root = root
        self.name = root.resolve().name
        if not root.is_dir():
            raise ValueError(f"{root}: no such data set folder")
        ann = root / "annotations.json"
        if not ann.is_file():
            if (root / "annotations").is_dir():
                raise ValueError(f"{root}: a Pascal VOC folder; edge import merge takes simulated (COCO) data sets "
                                 "only")
            raise ValueError(f"{root}: not a simulated detection data set (no annotations.json)")
        try:
            self.coco = json.loads(ann.read_text())
        except json.JSONDecodeError as exc:
            raise ValueError(f"{ann}: not JSON ({exc.msg} at line {exc.lineno})") from None
        if not isinstance(self.coco, dict) or not all(isinstance(self.coco.get(k), list)
                                                      for k in ("images", "categories")):
            raise ValueError(f"{ann}: not COCO (expected lists 'images' and 'categories')")
        try:
            self._read(root, ann)
        except (KeyError, TypeError, AttributeError) as exc:
            raise ValueError(f"{ann}: not COCO as the simulator writes it ({type(exc).__name__}: {exc})") from None
        names = list(self.basename.values())
        known = set(names)
        # the split load_detection_set gives: splits/<split>.txt, else its hash split
        self.splits = {s: _split_names(root, s, None, names) for s in ("train", "test")}
        for split, listed in self.splits.items():
            stray = next((n for n in listed if n not in known), None)
            if stray is not None:
                raise ValueError(f"{root / 'splits' / (split + '.txt')}: {stray!r} is not in annotations.json")
        self.own_splits = all((root / "splits" / f"{s}.txt").is_file() for s in ("train", "test"))

    def _read(self, root: Path, ann: Path) -> None:
        self.categories = self.coco["categories"]
        self.classes = [str(c.get("name")) for c in self.categories]
        self.images = sorted(self.coco["images"], key=lambda im: im["id"])
        self.annotations = sorted(self.coco.get("annotations") or [], key=lambda a: a["id"])
        meta = root / "dataset.json"
        try:
            self.meta = json.loads(meta.read_text()) if meta.is_file() else None
        except json.JSONDecodeError as exc:
            raise ValueError(f"{meta}: not JSON ({exc.msg} at line {exc.lineno})") from None
        self.basename = {im["id"]: Path(im["file_name"]).name for im in self.images}
        seen = Counter(self.basename.values())
        dup = next((n for n, k in seen.items() if k > 1), None)
        if dup is not None:
            raise ValueError(f"{ann}: two images named {dup!r}")
        for name in self.basename.values():
            if not (root / "images" / name).is_file():
                raise FileNotFoundError(f"{root / 'images' / name}: listed in the annotations but missing")
        cat_ids = {c["id"] for c in self.categories}
        for a in self.annotations:
            if a.get("image_id") not in self.basename or a.get("category_id") not in cat_ids:
                raise ValueError(f"{ann}: annotation {a.get('id')} names an unknown image or category")

    def prefixed(self, name: str) -> str:
        return f"{self.name}-{name}"


def _first_difference(a: list[str], b: list[str]) -> str:
    for i, (x, y) in enumerate(zip(a, b)):
        if x != y:
            return f"category {i + 1} is {y!r}, not {x!r}"
    if len(b) < len(a):
        return f"{len(b)} categories, not {len(a)} (no {a[len(b)]!r})"
    return f"{len(b)} categories, not {len(a)} (an extra {b[len(a)]!r})"


def _place(src: Path, dst: Path) -> bool:
    """Hard-links ``src`` at ``dst``, or copies it where linking fails (another file system,
    no link support); True when linked."""
    try:
        os.link(src, dst)
        return True
    except OSError:
        shutil.copy2(src, dst)
        return False


def _prepare_out(out: Path, sources: list[_Source], force: bool) -> None:
    resolved = out.resolve()
    for s in sources:
        r = s.root.resolve()
        if resolved == r or resolved in r.parents:
            raise ValueError(f"--out {out} is or holds the source {s.root}")
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out}: exists and is not a folder")
    if out.is_dir() and any(out.iterdir()):
        if not force:
            raise ValueError(f"--out {out}: exists and is not empty (--force replaces its data set files)")
        for name in WRITES:
            path = out / name
            if path.is_dir() and not path.is_symlink():
                shutil.rmtree(path)
            elif path.exists() or path.is_symlink():
                path.unlink()
    (out / "images").mkdir(parents=True, exist_ok=True)
    (out / "splits").mkdir(exist_ok=True)


def merge_detection_sets(sources, out, force: bool = False, progress=None) -> dict:
    """Merges simulated (COCO) detection data sets with the same categories (names and order)
    into ``out``; returns the summary (also written as ``out/dataset.json``).

    Raises ValueError (one line) for fewer than two sources, a VOC or malformed source,
    categories that differ (naming the first difference), two sources with the same folder
    name, or a non-empty ``out`` without ``force``; nothing is written then."""
    roots = [Path(s) for s in sources]
    if len(roots) < 2:
        raise ValueError("give at least two data sets to merge")
    srcs = [_Source(r) for r in roots]
    first = srcs[0]
    for s in srcs[1:]:
        if s.classes != first.classes:
            raise ValueError(f"{s.root}: its categories differ from {first.root}'s: "
                             f"{_first_difference(first.classes, s.classes)}")
    names = Counter(s.name for s in srcs)
    dup = next((n for n, k in names.items() if k > 1), None)
    if dup is not None:
        twins = [str(s.root) for s in srcs if s.name == dup]
        raise ValueError(f"two sources are named {dup!r} ({' and '.join(twins)}): their images would share a "
                         "prefix; rename one")
    out = Path(out)
    _prepare_out(out, srcs, force)

    categories = [{"id": i + 1, "name": c["name"], "supercategory": c.get("supercategory", "landmark")}
                  for i, c in enumerate(first.categories)]
    images, annotations, train, test, parts = [], [], [], [], []
    train_boxes = dict.fromkeys(first.classes, 0)
    linked = copied = 0
    for s in srcs:
        new_id, s_linked = {}, 0
        cat = {c["id"]: i + 1 for i, c in enumerate(s.categories)}
        for im in s.images:
            name = s.basename[im["id"]]
            if _place(s.root / "images" / name, out / "images" / s.prefixed(name)):
                s_linked += 1
            new_id[im["id"]] = len(images) + 1
            images.append({**im, "id": len(images) + 1, "file_name": f"images/{s.prefixed(name)}", "source": s.name})
        train_set = set(s.splits["train"])
        for a in s.annotations:
            annotations.append({**a, "id": len(annotations) + 1, "image_id": new_id[a["image_id"]],
                                "category_id": cat[a["category_id"]]})
            if s.basename[a["image_id"]] in train_set:
                train_boxes[first.classes[cat[a["category_id"]] - 1]] += 1
        train += [f"images/{s.prefixed(n)}" for n in s.splits["train"]]
        test += [f"images/{s.prefixed(n)}" for n in s.splits["test"]]
        linked, copied = linked + s_linked, copied + len(s.images) - s_linked
        part = {"folder": s.name, "path": str(s.root.resolve()), "images": len(s.images),
                "train": len(s.splits["train"]), "test": len(s.splits["test"]), "boxes": len(s.annotations),
                "splits": "splits/*.txt" if s.own_splits else "hash", "dataset": s.meta}
        parts.append(part)
        if progress:
            progress(f"  {s.name}: {part['images']} images ({part['train']} train / {part['test']} test), "
                     f"{part['boxes']} boxes; {s_linked} linked, {len(s.images) - s_linked} copied")
    coco = {"info": {"description": f"edge merged detection data set: {', '.join(s.name for s in srcs)}"},
            "images": images, "annotations": annotations, "categories": categories}
    (out / "annotations.json").write_text(json.dumps(coco) + "\n")
    (out / "splits" / "train.txt").write_text("".join(f"{n}\n" for n in train))
    (out / "splits" / "test.txt").write_text("".join(f"{n}\n" for n in test))
    summary = {"source": MERGED_SOURCE, "sources": parts, "images": len(images), "train": len(train),
               "test": len(test), "boxes": len(annotations), "train_boxes_per_class": train_boxes,
               "classes": list(first.classes), "linked": linked, "copied": copied,
               "note": "several worlds: no geotags.csv and no landmarks.json (detector training only)"}
    cameras = [json.dumps((s.meta or {}).get("camera"), sort_keys=True) for s in srcs]
    if len(set(cameras)) == 1 and (first.meta or {}).get("camera") is not None:
        summary["camera"] = first.meta["camera"]
    (out / "dataset.json").write_text(json.dumps(summary, indent=1) + "\n")
    return summary
