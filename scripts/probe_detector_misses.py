"""What a detector does with each ground-truth box of one class: found (a detection of its class
at IoU >= 0.5), taken for another class (the best overlapping detection at IoU >= 0.5 is of
another class), poorly placed (its class, but IoU under 0.5), or missed; with the scores.

    .venv/bin/python scripts/probe_detector_misses.py --data ../shared/data/road-signs \\
        --model models/detector-edge-road-signs.int8.onnx --class trafficlight [--json]

The split is the model's own (its manifest's split file, beside the model), found as
``edge eval detector`` finds it.
Exploratory: it explains a class's AP, it does not score the model.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--model", required=True)
    ap.add_argument("--class", dest="cls", required=True, help="the class to look at")
    ap.add_argument("--split", default="test", choices=("train", "test", "all"))
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()

    from edge.detection.runtime import Detector
    from edge_tools.detection.datasets import load_detection_set
    from edge_tools.detection.evaluation import run_detector
    from edge_cli.detector_cmd import split_file_for
    from edge_tools.detection.metrics import iou_matrix

    try:
        det = Detector(args.model, threads=args.threads)
    except (OSError, ValueError) as exc:
        print(f"probe_detector_misses: {exc}", file=sys.stderr)
        return 2
    classes = list(det.classes)
    if args.cls not in classes:
        print(f"probe_detector_misses: the model knows no class {args.cls!r} (it knows {', '.join(classes)})",
              file=sys.stderr)
        return 2
    try:      # the split the model was trained with, found as `edge eval detector` finds it
        split_file = split_file_for(Path(args.model), det.entry, args.data)
        data = load_detection_set(args.data, args.split, classes=classes, split_file=split_file)
        gts, dets, _ = run_detector(det, data)
    except (OSError, ValueError) as exc:
        print(f"probe_detector_misses: {exc}", file=sys.stderr)
        return 2
    label = classes.index(args.cls) + 1
    rows = {"found": [], "another class": [], "poorly placed": [], "missed": []}
    own_scores = []
    for (gb, gl), (db, ds, dl) in zip(gts, dets):
        own_scores += [float(s) for s, lab in zip(ds, dl) if lab == label]
        for box, lab in zip(gb, gl):
            if lab != label:
                continue
            size = [round(float(box[2] - box[0])), round(float(box[3] - box[1]))]
            if len(db) == 0:
                rows["missed"].append({"box_wh_px": size})
                continue
            overlap = iou_matrix(box, db)[0]
            own = [k for k in range(len(dl)) if dl[k] == label]
            best_own = max(own, key=lambda k: overlap[k], default=None)
            best = int(np.argmax(overlap))
            if best_own is not None and overlap[best_own] >= 0.5:
                rows["found"].append({"box_wh_px": size, "score": round(float(ds[best_own]), 2),
                                      "iou": round(float(overlap[best_own]), 2)})
            elif overlap[best] >= 0.5:
                rows["another class"].append({"box_wh_px": size, "as": classes[dl[best] - 1],
                                              "score": round(float(ds[best]), 2)})
            elif best_own is not None and overlap[best_own] > 0.1:
                rows["poorly placed"].append({"box_wh_px": size, "score": round(float(ds[best_own]), 2),
                                              "iou": round(float(overlap[best_own]), 2)})
            else:
                rows["missed"].append({"box_wh_px": size})
    total = sum(len(v) for v in rows.values())
    out = {"model": args.model, "data": args.data, "split": args.split, "class": args.cls, "boxes": total,
           **{k: len(v) for k, v in rows.items()}, "detections_of_the_class": len(own_scores),
           "their_best_scores": sorted(round(s, 2) for s in own_scores)[-5:], "rows": rows}
    if args.json:
        print(json.dumps(out, indent=1))
    else:
        print(f"{args.cls}: {total} boxes in {len(data)} {args.split} images: "
              + ", ".join(f"{len(v)} {k}" for k, v in rows.items()))
        for k, v in rows.items():
            for r in v:
                print(f"  {k}: {r}")
        print(f"{len(own_scores)} detections of {args.cls} in all; the best scores {out['their_best_scores']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
