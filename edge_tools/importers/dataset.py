"""``edge import dataset``: a user's own labelled, geotagged photos in the data set layout.

Boxes come from a COCO JSON export (CVAT, Label Studio) or a folder of Pascal VOC XML
files; geotags from a CSV (``file``, ``latitude``, ``longitude`` and optionally
``compass``, degrees clockwise from magnetic north) or from each image's EXIF GPS tags
(GPSLatitude/Longitude, and GPSImgDirection for the compass; a true direction, 'T', is
turned magnetic with ``--declination``). Images without a geotag keep empty geotag
fields; the split is random with a seed. The result has the layout of
``sim/dataset.py``: images/, annotations.json (COCO), geotags.csv, splits/, dataset.json.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
from PIL import Image

from edge.angles import magnetic_from_true_deg, wrap_360

IMAGE_SUFFIXES = {".jpg", ".jpeg", ".png"}


def read_voc(folder: Path) -> dict[str, list[tuple[str, list[float]]]]:
    """{image file name (or, without <filename>, the XML's stem): [(class, [x, y, w, h])]}
    from Pascal VOC XML files. Coordinates are taken as the tools that write them today
    (LabelImg, CVAT) mean them: pixel positions of the box's corners, x = xmin,
    w = xmax - xmin."""
    out: dict[str, list] = {}
    for xml in sorted(folder.glob("*.xml")):
        root = ET.parse(xml).getroot()
        name = root.findtext("filename") or xml.stem
        boxes = []
        for obj in root.iter("object"):
            bb = obj.find("bndbox")
            x0, y0, x1, y1 = (float(bb.findtext(k)) for k in ("xmin", "ymin", "xmax", "ymax"))
            boxes.append((obj.findtext("name").strip(), [x0, y0, x1 - x0, y1 - y0]))
        out[name] = boxes
    return out


def read_coco(path: Path) -> dict[str, list[tuple[str, list[float]]]]:
    coco = json.loads(path.read_text())
    names = {c["id"]: c["name"] for c in coco["categories"]}
    files = {im["id"]: Path(im["file_name"]).name for im in coco["images"]}
    out: dict[str, list] = {f: [] for f in files.values()}
    for a in coco.get("annotations", []):
        out[files[a["image_id"]]].append((names[a["category_id"]], [float(v) for v in a["bbox"]]))
    return out


def _rational(v) -> float:
    try:
        return float(v)
    except TypeError:
        return v[0] / v[1]


def exif_geotag(path: Path, declination_deg: float = 0.0) -> dict | None:
    """Latitude, longitude and magnetic compass from an image's EXIF GPS, if present."""
    with Image.open(path) as img:
        gps = img.getexif().get_ifd(0x8825)
    if not gps or 2 not in gps or 4 not in gps:
        return None

    def dms(values, ref):
        d, m, s = (_rational(x) for x in values)
        sign = -1.0 if ref in ("S", "W") else 1.0
        return sign * (d + m / 60 + s / 3600)

    out = {"latitude": dms(gps[2], gps.get(1, "N")), "longitude": dms(gps[4], gps.get(3, "E")), "compass": None}
    if 17 in gps:  # GPSImgDirection, with 16 its reference: T true, M magnetic
        direction = _rational(gps[17])
        if gps.get(16, "M") == "T":
            direction = magnetic_from_true_deg(direction, declination_deg)
        out["compass"] = float(wrap_360(direction))
    return out


def import_dataset(images: str | os.PathLike, boxes: str | os.PathLike, out: str | os.PathLike,
                   geotags: str | os.PathLike | None = None, classes: list[str] | None = None,
                   test_fraction: float = 0.26, seed: int = 0, declination_deg: float = 0.0) -> dict:
    images, boxes, out = Path(images), Path(boxes), Path(out)
    labelled = read_coco(boxes) if boxes.is_file() else read_voc(boxes)
    files = sorted(p for p in images.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise ValueError(f"no images in {images}")
    found = sorted({cls for bs in labelled.values() for cls, _ in bs})
    classes = classes or found
    unknown = set(found) - set(classes)
    if unknown:
        raise ValueError(f"boxes of classes not in --classes: {sorted(unknown)}")
    tags: dict[str, dict] = {}
    if geotags is not None:
        with open(geotags, newline="") as handle:
            for row in csv.DictReader(handle):
                tags[Path(row["file"]).name] = {
                    "latitude": float(row["latitude"]), "longitude": float(row["longitude"]),
                    "compass": float(row["compass"]) if row.get("compass") not in (None, "") else None}
    (out / "images").mkdir(parents=True, exist_ok=True)
    (out / "splits").mkdir(exist_ok=True)
    categories = [{"id": i + 1, "name": c, "supercategory": "landmark"} for i, c in enumerate(classes)]
    cat_id = {c: i + 1 for i, c in enumerate(classes)}
    coco_images, annotations, rows = [], [], []
    skipped_boxes = 0
    for k, path in enumerate(files):
        target = out / "images" / path.name
        shutil.copyfile(path, target)
        with Image.open(path) as img:
            w, h = img.size
        coco_images.append({"id": k + 1, "file_name": f"images/{path.name}", "width": w, "height": h})
        for cls, (x, y, bw, bh) in labelled.get(path.name, labelled.get(path.stem, [])):
            x0, y0 = max(x, 0.0), max(y, 0.0)
            x1, y1 = min(x + bw, float(w)), min(y + bh, float(h))
            if x1 - x0 < 1 or y1 - y0 < 1:
                skipped_boxes += 1
                continue
            annotations.append({"id": len(annotations) + 1, "image_id": k + 1, "category_id": cat_id[cls],
                                "bbox": [x0, y0, x1 - x0, y1 - y0], "area": (x1 - x0) * (y1 - y0), "iscrowd": 0})
        tag = tags.get(path.name) or (exif_geotag(path, declination_deg) if geotags is None else None)
        rows.append([f"images/{path.name}", *(("", "", "") if tag is None else
                                              (f"{tag['latitude']:.8f}", f"{tag['longitude']:.8f}",
                                               "" if tag["compass"] is None else f"{tag['compass']:.2f}"))])
    with open(out / "geotags.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["file", "latitude", "longitude", "compass"])
        writer.writerows(rows)
    (out / "annotations.json").write_text(json.dumps({"images": coco_images, "annotations": annotations,
                                                      "categories": categories}) + "\n")
    order = np.random.default_rng(seed).permutation(len(files))
    n_test = int(round(test_fraction * len(files)))
    test = sorted(int(i) for i in order[:n_test])
    train = sorted(int(i) for i in order[n_test:])
    (out / "splits" / "train.txt").write_text("".join(f"images/{files[i].name}\n" for i in train))
    (out / "splits" / "test.txt").write_text("".join(f"images/{files[i].name}\n" for i in test))
    summary = {"source": "imported", "images_from": str(images), "boxes_from": str(boxes),
               "geotags_from": str(geotags) if geotags else "exif", "images": len(files), "train": len(train),
               "test": len(test), "boxes": len(annotations), "boxes_dropped_outside_image": skipped_boxes,
               "classes": classes, "geotagged": sum(1 for r in rows if r[1]), "seed": seed}
    (out / "dataset.json").write_text(json.dumps(summary, indent=1) + "\n")
    return summary
