"""Running a detector over a data set and scoring it (Table 1), with the paper's figures."""

from __future__ import annotations

import time

import cv2
import numpy as np

from .datasets import DetectionSet
from .metrics import table1

# Table 1 of Nilwong et al. (2019): AP per class at IoU 0.5 and 0.7, and the means.
PAPER_TABLE1 = {
    "ap50": {"FamilyMart": 0.9024, "CocaCola": 0.8281, "BicycleLane": 0.8040, "NoTruck": 0.8573,
             "Crossing": 0.8500, "Lawson": 0.7682, "TimesParking": 0.6156, "LawsonParking": 0.8360,
             "RoadSign 1": 0.9904},
    "ap70": {"FamilyMart": 0.8786, "CocaCola": 0.5823, "BicycleLane": 0.5466, "NoTruck": 0.8573,
             "Crossing": 0.8500, "Lawson": 0.7206, "TimesParking": 0.4966, "LawsonParking": 0.7815,
             "RoadSign 1": 0.9235},
    "map50": 0.8280, "map70": 0.7375,
}


def run_detector(detector, dataset: DetectionSet, progress=None) -> tuple[list, list, list[float]]:
    """Ground truth and detections per image (labels in the detector's class order), and the
    detector's time per image (s, preprocessing to detections)."""
    index = {c: i + 1 for i, c in enumerate(detector.classes)}
    remap = np.array([0] + [index.get(c, -1) for c in dataset.classes])
    gts, dets, times = [], [], []
    t_start = time.time()
    for i, s in enumerate(dataset.samples):
        bgr = cv2.imread(str(s.image), cv2.IMREAD_COLOR)
        if bgr is None:
            raise OSError(f"{s.image}: cannot read the image")
        t = time.perf_counter()
        d = detector.detect(bgr)
        times.append(time.perf_counter() - t)
        gts.append((s.boxes, remap[s.labels] if len(s.labels) else s.labels))
        dets.append((d.boxes, d.scores, d.labels))
        if progress and ((i + 1) % 100 == 0 or i + 1 == len(dataset)):
            rate = (i + 1) / (time.time() - t_start)
            progress(f"  detected {i + 1}/{len(dataset)} images ({rate:.0f}/s)")
    return gts, dets, times


def evaluate_detector(detector, dataset: DetectionSet, method: str = "all-point", progress=None,
                      keep: bool = False) -> dict:
    """Table 1 for ``detector`` on ``dataset``: ap50/ap70 per class, map50/map70, images,
    model, method, and the mean time per image (ms). ``keep`` also returns the raw results
    (``_gts``, ``_dets``) for plots."""
    missing = [c for c in dataset.classes if c not in detector.classes]
    if missing:
        raise ValueError(f"the model does not know the data set's classes {missing}")
    gts, dets, times = run_detector(detector, dataset, progress)
    res = table1(gts, dets, list(detector.classes), method=method)
    res.update({"images": len(dataset), "model": str(detector.path), "data": str(dataset.root),
                "split": dataset.split, "method": method, "ms_per_image": 1000 * float(np.mean(times))})
    if keep:
        res["_gts"], res["_dets"] = gts, dets
    return res


def format_table1(res: dict, paper: dict | None = None) -> str:
    """Table 1 as text, with the paper's column when its classes are the same."""
    classes = list(res["ap50"])
    show_paper = paper is not None and set(classes) == set(paper["ap50"])
    head = f"{'class':<16}{'AP@0.5':>9}{'AP@0.7':>9}"
    if show_paper:
        head += f"{'paper@0.5':>11}{'paper@0.7':>11}"
    lines = [head, "-" * len(head)]
    for i, c in enumerate(classes, 1):
        row = f"{str(i) + ' ' + c:<16}{res['ap50'][c]:>9.4f}{res['ap70'][c]:>9.4f}"
        if show_paper:
            row += f"{paper['ap50'][c]:>11.4f}{paper['ap70'][c]:>11.4f}"
        lines.append(row)
    row = f"{'mean':<16}{res['map50']:>9.4f}{res['map70']:>9.4f}"
    if show_paper:
        row += f"{paper['map50']:>11.4f}{paper['map70']:>11.4f}"
    lines.append(row)
    return "\n".join(lines)
