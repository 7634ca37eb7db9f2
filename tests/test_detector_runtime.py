"""The run-time detector (no torch): letterboxing, post-processing, the FFNN's input selection,
the manifest's integrity check."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from conftest import skip_or_fail, skip_or_fail_unless

from edge.detection.manifest import ModelIntegrityError, entry_for, sha256_file, upsert_entry
from edge.detection.postprocess import postprocess
from edge.detection.preprocess import letterbox, normalise
from edge.detection.selection import top_two_per_class


@settings(max_examples=30, deadline=None)
@given(st.integers(40, 900), st.integers(40, 900))
def test_letterbox_keeps_aspect_and_maps_boxes_back(w, h):
    img = np.zeros((h, w, 3), np.uint8)
    img[..., 2] = 255                                        # red in BGR
    rgb, lb = letterbox(img, 320, 240)
    assert rgb.shape == (240, 320, 3)
    assert abs(lb.width - w * lb.scale) <= 0.5 and abs(lb.height - h * lb.scale) <= 0.5
    assert lb.width == 320 or lb.height == 240
    assert (rgb[: lb.height, : lb.width, 0] == 255).all()   # RGB now
    if lb.width < 320:
        assert (rgb[:, lb.width:] == 128).all()
    box = np.array([[0.1 * w, 0.2 * h, 0.6 * w, 0.9 * h]])
    np.testing.assert_allclose(lb.to_image(box * lb.scale, w, h), box, rtol=1e-9)


def test_normalise_layout_and_values():
    rgb = np.zeros((2, 3, 3), np.uint8)
    rgb[..., 0] = 255
    x = normalise(rgb, [0.5, 0.5, 0.5], [0.25, 0.25, 0.25])
    assert x.shape == (1, 3, 2, 3) and x.dtype == np.float32
    assert np.allclose(x[0, 0], 2.0) and np.allclose(x[0, 1], -2.0)


def test_postprocess_nms_is_per_class_and_sorted():
    rois = np.array([[10, 10, 50, 50], [12, 12, 52, 52], [100, 100, 140, 140]], np.float32)
    probs = np.array([[0.1, 0.8, 0.1], [0.1, 0.3, 0.6], [0.28, 0.7, 0.02]], np.float32)
    deltas = np.zeros((3, 8), np.float32)
    boxes, scores, labels = postprocess(rois, probs, deltas, 320, 240)
    # class 1: rois 0 and 2 (roi 1 is suppressed by roi 0); class 2: roi 1 (0.6) suppresses roi 0
    # (0.1), and roi 2 is below the score threshold
    assert labels.tolist() == [1, 1, 2]
    np.testing.assert_allclose(scores, [0.8, 0.7, 0.6])
    np.testing.assert_allclose(boxes[2], rois[1])
    assert (np.diff(scores) <= 0).all()


def test_postprocess_clips_to_the_input():
    rois = np.array([[300, 200, 340, 260]], np.float32)
    boxes, _, _ = postprocess(rois, np.array([[0.0, 1.0]], np.float32), np.zeros((1, 4), np.float32), 320, 240)
    np.testing.assert_allclose(boxes[0], [300, 200, 320, 240])


def test_top_two_per_class_layout():
    boxes = np.array([[1, 2, 11, 22], [5, 5, 6, 6], [30, 40, 35, 50], [7, 7, 9, 9]], float)
    scores = np.array([0.5, 0.9, 0.8, 0.1])
    labels = np.array([3, 3, 3, 1])
    v = top_two_per_class(boxes, scores, labels, 9)
    assert v.shape == (72,)
    grid = v.reshape(9, 2, 4)
    np.testing.assert_allclose(grid[2, 0], [5, 5, 1, 1])        # the best of class 3
    np.testing.assert_allclose(grid[2, 1], [30, 40, 5, 10])     # second best; the third is dropped
    np.testing.assert_allclose(grid[0, 0], [7, 7, 2, 2])
    assert not grid[0, 1].any() and not grid[1].any() and not grid[3:].any()


def test_manifest_refuses_a_model_whose_hash_differs(tmp_path):
    model = tmp_path / "m.onnx"
    model.write_bytes(b"not really a model")
    upsert_entry(tmp_path / "manifest.json", {"file": "m.onnx", "sha256": sha256_file(model)})
    assert entry_for(model)["file"] == "m.onnx"
    model.write_bytes(b"tampered")
    with pytest.raises(ModelIntegrityError, match="sha256"):
        entry_for(model)
    other = tmp_path / "other.onnx"
    other.write_bytes(b"x")
    with pytest.raises(ValueError, match="not listed"):
        entry_for(other)


SHIPPED = sorted(p for p in (__import__("pathlib").Path(__file__).parents[1] / "models").glob("detector-*.onnx"))


@skip_or_fail_unless(bool(SHIPPED), "no shipped detectors in models/", "MODELS")
def test_shipped_models_match_their_manifest():
    from edge.detection.manifest import load_manifest, manifest_path_for

    manifest = load_manifest(manifest_path_for(SHIPPED[0]))
    listed = {m["file"] for m in manifest["models"]}
    for path in SHIPPED:
        assert path.name in listed
        e = entry_for(path, manifest)
        for key in ("classes", "input", "normalisation", "training", "metrics", "macs"):
            assert e[key], (path.name, key)
        assert e["training"]["command"].startswith("edge train detector")


@skip_or_fail_unless(bool(SHIPPED), "no shipped detectors in models/", "MODELS")
def test_detector_loads_only_after_the_check_and_honours_threads(tmp_path):
    from edge.detection.runtime import Detector

    int8 = [p for p in SHIPPED if p.name.endswith(".int8.onnx")]
    if not int8:
        skip_or_fail("no int8 detector shipped", "MODELS")
    src = int8[0]
    model = tmp_path / src.name
    shutil.copy(src, model)
    manifest = json.loads((src.parent / "manifest.json").read_text())
    (tmp_path / "manifest.json").write_text(json.dumps(manifest))
    det = Detector(model, threads=1)
    assert det.session.get_session_options().intra_op_num_threads == 1
    out = det.detect(np.full((240, 320, 3), 90, np.uint8))
    assert out.boxes.shape[1:] == (4,) and len(out.ffnn_input()) == len(det.classes) * 8
    with open(model, "ab") as fh:
        fh.write(b"\0")
    with pytest.raises(ModelIntegrityError):
        Detector(model)
