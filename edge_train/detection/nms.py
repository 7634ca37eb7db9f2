"""Greedy non-maximum suppression that exports to ONNX ``NonMaxSuppression``.

Semantics are ONNX's (and onnxruntime's): boxes are visited in decreasing score, a box is
suppressed when its IoU with a kept box is strictly greater than ``iou_threshold``, at most
``max_keep`` boxes are kept, and a pair whose union is empty has IoU 0.
"""

from __future__ import annotations

import torch

from .box_ops import box_iou


def _nms_eager(boxes: torch.Tensor, scores: torch.Tensor, iou_threshold: float, max_keep: int) -> torch.Tensor:
    """Each kept box is compared with the boxes after it only (not the whole N x N matrix), so
    keeping K of N costs about K x N IoUs: 10 times less for the RPN's 3000 -> 300."""
    order = torch.argsort(scores, descending=True, stable=True)
    ordered = boxes[order]
    n = order.numel()
    alive = torch.ones(n, dtype=torch.bool)
    keep = []
    i = 0
    while i < n and len(keep) < max_keep:
        keep.append(i)
        if len(keep) >= max_keep or i + 1 >= n:
            break
        rest = alive[i + 1:]
        rest &= ~(box_iou(ordered[i:i + 1], ordered[i + 1:])[0] > iou_threshold)
        left = torch.nonzero(rest)
        if left.numel() == 0:
            break
        i = i + 1 + int(left[0])
    return order[torch.tensor(keep, dtype=torch.int64)]


class _NMS(torch.autograd.Function):
    @staticmethod
    def forward(ctx, boxes, scores, iou_threshold: float, max_keep: int):
        return _nms_eager(boxes, scores, iou_threshold, max_keep)

    @staticmethod
    def symbolic(g, boxes, scores, iou_threshold: float, max_keep: int):
        zero = g.op("Constant", value_t=torch.tensor([0], dtype=torch.int64))
        b = g.op("Unsqueeze", boxes, zero)                                  # (1, N, 4)
        s = g.op("Unsqueeze", g.op("Unsqueeze", scores, zero), zero)        # (1, 1, N)
        selected = g.op("NonMaxSuppression", b, s,
                        g.op("Constant", value_t=torch.tensor([max_keep], dtype=torch.int64)),
                        g.op("Constant", value_t=torch.tensor([iou_threshold], dtype=torch.float32)))
        return g.op("Gather", selected, g.op("Constant", value_t=torch.tensor(2, dtype=torch.int64)), axis_i=1)


def nms(boxes: torch.Tensor, scores: torch.Tensor, iou_threshold: float, max_keep: int) -> torch.Tensor:
    """Indices (int64) of the kept boxes, highest score first. ``boxes`` (N, 4), ``scores`` (N,)."""
    if boxes.shape[0] == 0:
        return torch.zeros(0, dtype=torch.int64)
    return _NMS.apply(boxes, scores, float(iou_threshold), int(max_keep))


def batched_nms(boxes: torch.Tensor, scores: torch.Tensor, classes: torch.Tensor,
                iou_threshold: float, max_keep: int) -> torch.Tensor:
    """NMS within each class (boxes of different classes never suppress each other); the kept
    indices in decreasing score, ties in index order, at most ``max_keep``. Eager only (the
    final post-processing runs in the runtime, which mirrors this)."""
    if boxes.shape[0] == 0:
        return torch.zeros(0, dtype=torch.int64)
    kept = []
    for c in torch.unique(classes):
        idx = torch.nonzero(classes == c).flatten()
        kept.append(idx[_nms_eager(boxes[idx], scores[idx], iou_threshold, idx.numel())])
    keep = torch.sort(torch.cat(kept)).values
    order = torch.argsort(scores[keep], descending=True, stable=True)
    return keep[order][:max_keep]
