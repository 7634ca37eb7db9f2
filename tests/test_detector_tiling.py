"""Tiled inference (edge/detection/tiling.py): the crops cover the image, a box a crop edge cuts
is dropped, an object cut by a crop comes back once and whole, and on real photos the shipped
road-sign detector with tiles keeps what the whole image found."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from edge.detection.tiling import detect_tiled, uncut, windows

MODELS = Path(__file__).resolve().parents[1] / "models"


@settings(max_examples=60, deadline=None)
@given(st.integers(16, 2000), st.integers(16, 2000), st.integers(2, 4), st.floats(0.3, 0.9))
def test_windows_cover_the_image_and_stay_inside(w, h, n, fraction):
    wins = windows(w, h, n, fraction)
    assert len(wins) == n * n
    cover = np.zeros((h, w), bool)
    for x0, y0, x1, y1 in wins:
        assert 0 <= x0 < x1 <= w and 0 <= y0 < y1 <= h
        assert abs((x1 - x0) - w * fraction) <= 1 and abs((y1 - y0) - h * fraction) <= 1
        cover[y0:y1, x0:x1] = True
    if fraction * n >= 1.0 + 2.0 / min(w, h):           # the crops reach across (rounding aside)
        assert cover.all()


def test_windows_refuse_a_bad_fraction_and_one_tile_is_none():
    assert windows(320, 240, 1, 0.6) == []
    with pytest.raises(ValueError, match="tile fraction"):
        windows(320, 240, 2, 1.0)


def test_a_box_on_an_inner_crop_edge_is_cut_one_on_the_image_border_is_not():
    win = (0, 0, 60, 60)                                 # the top-left crop of a 100 x 100 image
    boxes = np.array([[10, 10, 30, 30],                  # inside
                      [50, 10, 60, 30],                  # on the crop's right edge, inside the image: cut
                      [0, 0, 20, 20],                    # on the image's border: whole
                      [10, 40, 30, 59.5]], float)        # within 2 px of the crop's bottom edge: cut
    assert uncut(boxes, win, 100, 100).tolist() == [True, False, True, False]


def _blobs(image: np.ndarray):
    """A real, tiny detector: bright blobs by connected components, score by their size."""
    grey = image if image.ndim == 2 else image[..., 0]
    n, _, stats, _ = cv2.connectedComponentsWithStats((grey > 128).astype(np.uint8))
    boxes = np.array([[x, y, x + w, y + h] for x, y, w, h, _ in stats[1:]], float).reshape(-1, 4)
    scores = np.array([min(0.5 + a / 1e4, 0.99) for *_, a in stats[1:]])
    return boxes, scores, np.ones(len(boxes), np.int64)


def test_an_object_a_crop_cuts_comes_back_once_and_whole():
    img = np.zeros((200, 300, 3), np.uint8)
    img[100:140, 170:200] = 255                          # across the top-left crop's right edge (x = 180)
    img[20:28, 20:26] = 255                              # small, inside the top-left crop
    boxes, scores, labels = detect_tiled(_blobs, img, 2, 0.6, 0.5, 100)
    got = sorted(map(tuple, boxes.round().astype(int).tolist()))
    assert got == [(20, 20, 26, 28), (170, 100, 200, 140)]
    assert list(scores) == sorted(scores, reverse=True) and set(labels) == {1}


def test_real_photos_the_tiled_road_sign_detector_keeps_the_whole_image_boxes(shared_data):
    from edge.detection.runtime import Detector
    from edge_tools.detection.datasets import load_detection_set

    model = MODELS / "detector-edge-road-signs-e70.int8.onnx"
    whole, tiled = Detector(model, threads=1), Detector(model, threads=1, tiles=2)
    ds = load_detection_set(shared_data / "road-signs", "test", classes=whole.classes,
                            split_file=MODELS / "road-signs-split.json")
    from edge_tools.detection.metrics import iou_matrix
    for s in ds.samples[:6]:
        img = cv2.imread(str(s.image))
        a, b = whole.detect(img), tiled.detect(img)
        assert len(b) >= 1 and np.all(b.boxes[:, 2] <= img.shape[1] + 1e-6) and np.all(b.boxes[:, 3] <= img.shape[0] + 1e-6)
        iou = iou_matrix(a.boxes, b.boxes)
        for i in range(len(a)):                          # kept, or beaten by an overlapping box of its class
            same = (b.labels == a.labels[i]) & (iou[i] > whole.nms_threshold - 1e-9) | (iou[i] > 0.999)
            assert same.any() and b.scores[same].max() >= a.scores[i] - 1e-6
