"""Average precision (Table 1): hand-worked cases, properties, and pycocotools on the same
detections."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import import_or_fail
from hypothesis import given, settings
from hypothesis import strategies as st

from edge_tools.detection.metrics import average_precision, class_curves, iou_matrix, match_image, table1


def test_perfect_detections_score_one():
    gt = [(np.array([[0, 0, 10, 10], [20, 20, 40, 40]], float), np.array([1, 2]))]
    det = [(gt[0][0].copy(), np.array([0.9, 0.8]), np.array([1, 2]))]
    res = table1(gt, det, ["a", "b"])
    assert res["ap50"] == {"a": 1.0, "b": 1.0} and res["map70"] == 1.0


def test_hand_worked_all_point_ap():
    # one class, 4 objects; ranked detections: TP, FP, TP, TP, FP -> precision 1, 1/2, 2/3, 3/4
    # at recalls 1/4, 1/4, 2/4, 3/4; all-point envelope: 1 * 1/4 + 3/4 * 1/2 = 0.625
    gt_boxes = np.array([[0, 0, 10, 10], [20, 0, 30, 10], [40, 0, 50, 10], [60, 0, 70, 10]], float)
    det_boxes = np.array([[0, 0, 10, 10], [100, 0, 110, 10], [20, 0, 30, 10], [40, 0, 50, 10],
                          [200, 0, 210, 10]], float)
    scores = np.array([0.9, 0.8, 0.7, 0.6, 0.5])
    cu = class_curves([(gt_boxes, np.ones(4, int))], [(det_boxes, scores, np.ones(5, int))], 1, 0.5)[0]
    assert cu.tp.tolist() == [True, False, True, True, False]
    assert cu.ap("all-point") == pytest.approx(0.625)


def test_iou_threshold_separates_loose_boxes():
    gt = np.array([[0, 0, 10, 10]], float)
    loose = np.array([[0, 0, 10, 16]], float)           # IoU 100/160 = 0.625
    assert iou_matrix(gt, loose)[0, 0] == pytest.approx(0.625)
    assert match_image(gt, loose, np.array([1.0]), 0.5).tolist() == [True]
    assert match_image(gt, loose, np.array([1.0]), 0.7).tolist() == [False]


def test_duplicates_are_false_positives():
    gt = np.array([[0, 0, 10, 10]], float)
    dets = np.array([[0, 0, 10, 10], [0, 0, 10, 10.5]], float)
    assert match_image(gt, dets, np.array([0.5, 0.9]), 0.5).tolist() == [True, False]


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(0, 1), min_size=1, max_size=30), st.integers(1, 40))
def test_ap_is_a_fraction_and_monotone_in_the_ranking(flags, n_gt):
    tp = np.array([f > 0.5 for f in flags])
    n_gt = max(n_gt, int(tp.sum()))
    rec = np.cumsum(tp) / n_gt
    prec = np.cumsum(tp) / np.arange(1, len(tp) + 1)
    for method in ("all-point", "coco101"):
        ap = average_precision(rec, prec, method)
        assert 0.0 <= ap <= 1.0 + 1e-12
    # putting every true positive first can only help
    best = np.sort(tp)[::-1]
    rec_b = np.cumsum(best) / n_gt
    prec_b = np.cumsum(best) / np.arange(1, len(best) + 1)
    assert average_precision(rec_b, prec_b) >= average_precision(rec, prec) - 1e-12


def synthetic_results(seed: int, n_images: int = 40, n_classes: int = 3):
    rng = np.random.default_rng(seed)
    gts, dets = [], []
    for _ in range(n_images):
        n = rng.integers(0, 5)
        xy = rng.uniform(0, 200, (n, 2))
        wh = rng.uniform(5, 60, (n, 2))
        g = np.concatenate((xy, xy + wh), 1)
        gl = rng.integers(1, n_classes + 1, n)
        keep = rng.random(n) < 0.8
        jitter = rng.normal(0, 0.12, (n, 4)) * np.concatenate((wh, wh), 1)
        d = (g + jitter)[keep]
        dl = gl[keep].copy()
        flip = rng.random(len(dl)) < 0.1
        dl[flip] = rng.integers(1, n_classes + 1, flip.sum())
        m = rng.integers(0, 4)
        fxy = rng.uniform(0, 200, (m, 2))
        d = np.concatenate((d, np.concatenate((fxy, fxy + rng.uniform(5, 60, (m, 2))), 1)))
        dl = np.concatenate((dl, rng.integers(1, n_classes + 1, m)))
        dets.append((d, rng.random(len(dl)), dl))
        gts.append((g, gl))
    return gts, dets


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_coco101_equals_pycocotools(seed):
    import_or_fail("pycocotools", "DEV", "pycocotools is a dev dependency")
    from pycocotools.coco import COCO
    from pycocotools.cocoeval import COCOeval

    classes = ["a", "b", "c"]
    gts, dets = synthetic_results(seed)
    images, annotations, results = [], [], []
    for i, ((g, gl), (d, ds, dl)) in enumerate(zip(gts, dets), 1):
        images.append({"id": i, "width": 260, "height": 260})
        for b, c in zip(g, gl):
            annotations.append({"id": len(annotations) + 1, "image_id": i, "category_id": int(c), "iscrowd": 0,
                                "bbox": [b[0], b[1], b[2] - b[0], b[3] - b[1]], "area": (b[2] - b[0]) * (b[3] - b[1])})
        for b, s, c in zip(d, ds, dl):
            results.append({"image_id": i, "category_id": int(c), "score": float(s),
                            "bbox": [b[0], b[1], b[2] - b[0], b[3] - b[1]]})
    coco = COCO()
    coco.dataset = {"images": images, "annotations": annotations,
                    "categories": [{"id": k + 1, "name": c} for k, c in enumerate(classes)]}
    coco.createIndex()
    ev = COCOeval(coco, coco.loadRes(results), "bbox")
    ev.params.iouThrs = np.array([0.5, 0.7])
    ev.evaluate()
    ev.accumulate()
    ours = table1(gts, dets, classes, method="coco101")
    for t, key in enumerate(("ap50", "ap70")):
        for k, c in enumerate(classes):
            p = ev.eval["precision"][t, :, k, 0, -1]       # area "all", maxDets 100
            want = float(np.mean(p[p > -1])) if (p > -1).any() else float("nan")
            assert ours[key][c] == pytest.approx(want, abs=1e-9), (key, c)
    # the default (all-point) is close to, and never far from, the 101-point figure
    allpoint = table1(gts, dets, classes)
    assert abs(allpoint["map50"] - ours["map50"]) < 0.02
