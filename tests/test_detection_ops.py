"""The Faster R-CNN building blocks (torch) against plain references, and their ONNX export."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import import_or_fail
from hypothesis import given, settings
from hypothesis import strategies as st

torch = import_or_fail("torch", "TRAIN", "the train extra (torch) is not installed")
ort = import_or_fail("onnxruntime", "TRAIN")

from edge.detection.postprocess import decode as np_decode  # noqa: E402
from edge.detection.postprocess import nms as np_nms  # noqa: E402
from edge_train.detection.anchors import AnchorGenerator  # noqa: E402
from edge_train.detection.box_coder import BoxCoder  # noqa: E402
from edge_train.detection.box_ops import box_iou  # noqa: E402
from edge_train.detection.matcher import BELOW_LOW, BETWEEN, Matcher, sample_balanced  # noqa: E402
from edge_train.detection.nms import batched_nms, nms  # noqa: E402
from edge_train.detection.roi_ops import roi_align, roi_pool  # noqa: E402
from edge_train.detection.rpn import RegionProposalNetwork  # noqa: E402


def random_boxes(rng, n, size=100.0):
    xy = rng.uniform(0, size, (n, 2))
    wh = rng.uniform(1, size / 2, (n, 2))
    return np.concatenate((xy, xy + wh), axis=1).astype(np.float32)


def test_anchor_order_matches_the_flattened_head_output():
    gen = AnchorGenerator((8, 16), (0.5, 1.0, 2.0), stride=4, offset=2.0)
    a = gen.grid(3, 5)
    assert a.shape == (3 * 5 * 6, 4)
    # anchor (i=1, j=2, a=4): centre (2*4+2, 1*4+2) = (10, 6), size 16, ratio 1.0 -> 16 x 16
    row = (1 * 5 + 2) * 6 + 4
    np.testing.assert_allclose(a[row].numpy(), [2.0, -2.0, 18.0, 14.0])
    # the head's channel a of cell (i, j) lands on that row after RegionProposalNetwork.flatten
    obj = torch.zeros(1, 6, 3, 5)
    obj[0, 4, 1, 2] = 1.0
    flat, _ = RegionProposalNetwork.flatten(obj, torch.zeros(1, 24, 3, 5))
    assert int(flat[0].argmax()) == row
    w, h = (a[:, 2] - a[:, 0]), (a[:, 3] - a[:, 1])
    np.testing.assert_allclose(sorted(set(np.round((h / w).numpy(), 4))), [0.5, 1.0, 2.0], rtol=1e-4)


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 10_000))
def test_box_coder_round_trip_and_numpy_twin(seed):
    rng = np.random.default_rng(seed)
    boxes, refs = torch.from_numpy(random_boxes(rng, 20)), torch.from_numpy(random_boxes(rng, 20))
    coder = BoxCoder((10.0, 10.0, 5.0, 5.0))
    d = coder.encode(boxes, refs)
    back = coder.decode(d, refs)[:, 0]
    np.testing.assert_allclose(back.numpy(), boxes.numpy(), atol=1e-3)
    np.testing.assert_allclose(np_decode(d.numpy(), refs.numpy())[:, 0], back.numpy(), atol=1e-4)


def test_matcher_thresholds_and_low_quality_matches():
    gt = torch.tensor([[0.0, 0, 10, 10], [50, 50, 60, 60]])
    preds = torch.tensor([[0.0, 0, 10, 10],      # IoU 1 with gt 0
                          [0.0, 0, 10, 14],      # 0.714 -> gt 0
                          [0.0, 0, 10, 25],      # 0.4 -> between
                          [80, 80, 90, 90],      # 0 -> background
                          [50, 50, 60, 80]])     # 0.333 with gt 1: its best -> kept as a match
    m = Matcher(0.7, 0.3, allow_low_quality=True)(box_iou(gt, preds))
    assert m.tolist() == [0, 0, BETWEEN, BELOW_LOW, 1]
    m = Matcher(0.7, 0.3, allow_low_quality=False)(box_iou(gt, preds))
    assert m.tolist() == [0, 0, BETWEEN, BELOW_LOW, BETWEEN]


def test_balanced_sampler_respects_the_fraction_and_ignores():
    labels = torch.tensor([1] * 10 + [0] * 300 + [-1] * 50)
    pos, neg = sample_balanced(labels, 256, 0.5)
    assert pos.numel() == 10 and neg.numel() == 246
    assert (labels[pos] == 1).all() and (labels[neg] == 0).all()
    assert len(set(pos.tolist()) | set(neg.tolist())) == 256


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10_000), st.sampled_from([0.3, 0.5, 0.7]))
def test_nms_agrees_with_numpy_and_onnxruntime(seed, thr):
    rng = np.random.default_rng(seed)
    boxes = random_boxes(rng, 60)
    scores = rng.permutation(60).astype(np.float32) / 60        # distinct scores
    keep_t = nms(torch.from_numpy(boxes), torch.from_numpy(scores), thr, 1000).numpy()
    keep_n = np_nms(boxes, scores, thr)
    assert keep_t.tolist() == keep_n.tolist()
    # reference: greedy by definition
    order, ref = list(np.argsort(-scores)), []
    iou = box_iou(torch.from_numpy(boxes), torch.from_numpy(boxes)).numpy()
    for i in order:
        if all(iou[i, k] <= thr for k in ref):
            ref.append(i)
    assert ref == keep_n.tolist()


def test_nms_exports_to_onnx_nonmaxsuppression(tmp_path):
    class Graph(torch.nn.Module):
        def forward(self, boxes, scores):
            return boxes[nms(boxes, scores, 0.5, 7)]

    rng = np.random.default_rng(1)
    boxes, scores = random_boxes(rng, 50), rng.permutation(50).astype(np.float32)
    path = tmp_path / "nms.onnx"
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(Graph(), (torch.from_numpy(boxes), torch.from_numpy(scores)), str(path), dynamo=False,
                          opset_version=17, input_names=["b", "s"], dynamic_axes={"b": {0: "n"}, "s": {0: "n"}})
    import onnx
    assert "NonMaxSuppression" in {n.op_type for n in onnx.load(str(path)).graph.node}
    got = ort.InferenceSession(str(path)).run(None, {"b": boxes, "s": scores})[0]
    want = boxes[np_nms(boxes, scores, 0.5)[:7]]
    np.testing.assert_array_equal(got, want)


def test_batched_nms_keeps_overlapping_boxes_of_different_classes():
    boxes = torch.tensor([[0.0, 0, 10, 10], [0, 0, 10, 10], [1, 1, 10, 10]])
    scores = torch.tensor([0.9, 0.8, 0.7])
    keep = batched_nms(boxes, scores, torch.tensor([1, 2, 1]), 0.5, 10)
    assert keep.tolist() == [0, 1]


def bilinear(feat, x, y):
    """Reference bilinear sample of feat (C, H, W) at continuous (x, y) in cells (cell centres at
    i + 0.5), outside the map clamped to the border (grid_sample's padding_mode="border")."""
    c, h, w = feat.shape
    u, v = np.clip(x - 0.5, 0, w - 1), np.clip(y - 0.5, 0, h - 1)
    x0, y0 = int(np.floor(u)), int(np.floor(v))
    out = np.zeros(c)
    for yy, wy in ((y0, 1 - (v - y0)), (y0 + 1, v - y0)):
        for xx, wx in ((x0, 1 - (u - x0)), (x0 + 1, u - x0)):
            if 0 <= yy < h and 0 <= xx < w:
                out += wy * wx * feat[:, yy, xx]
    return out


@pytest.mark.parametrize("pool", ["align", "max"])
@pytest.mark.parametrize("offset", [None, 0.5])
def test_roi_ops_against_a_direct_reference(pool, offset):
    rng = np.random.default_rng(0)
    feat = rng.normal(size=(3, 12, 16)).astype(np.float32)
    rois = np.array([[8.0, 4.0, 40.0, 30.0], [0.0, 0.0, 64.0, 48.0], [20.5, 10.25, 27.0, 19.0],
                     [-6.0, 40.0, 10.0, 60.0]], np.float32)
    scale, out_size, s = 0.25, 3, 2
    fn = roi_align if pool == "align" else roi_pool
    got = fn(torch.from_numpy(feat)[None], torch.from_numpy(rois), out_size, s, scale, offset).numpy()
    # pixel p -> cells with centres at j + 0.5: (p - offset) * scale + 0.5 (offset: cell 0's centre, px)
    shift = 0.0 if offset is None else (0.5 - offset * scale)
    for r, (x1, y1, x2, y2) in enumerate(rois * scale + shift):
        bw, bh = (x2 - x1) / out_size, (y2 - y1) / out_size
        for i in range(out_size):
            for j in range(out_size):
                samples = [bilinear(feat, x1 + (j + (b + 0.5) / s) * bw, y1 + (i + (a + 0.5) / s) * bh)
                           for a in range(s) for b in range(s)]
                want = np.mean(samples, axis=0) if pool == "align" else np.max(samples, axis=0)
                np.testing.assert_allclose(got[r, :, i, j], want, atol=1e-5)
