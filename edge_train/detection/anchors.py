"""Anchor boxes over one feature map."""

from __future__ import annotations

import torch


class AnchorGenerator:
    """Anchors of ``sizes`` (px, square root of the area) x ``ratios`` (height / width) at every
    cell of a feature map of ``stride`` px, centred at ``j * stride + offset`` (px).

    The order is location-major, then size, then ratio: anchor ``(i, j, a)`` is row
    ``(i * w + j) * A + a``, matching an RPN head's output reshaped from (A, h, w) to (h, w, A).
    """

    def __init__(self, sizes, ratios=(0.5, 1.0, 2.0), stride: int = 8, offset: float | None = None):
        self.sizes = tuple(float(s) for s in sizes)
        self.ratios = tuple(float(r) for r in ratios)
        self.stride = int(stride)
        self.offset = stride / 2.0 if offset is None else float(offset)

    @property
    def num_per_location(self) -> int:
        return len(self.sizes) * len(self.ratios)

    def cell_anchors(self) -> torch.Tensor:
        """(A, 4) anchors centred on the origin."""
        rows = []
        for s in self.sizes:
            for r in self.ratios:
                w = s / r ** 0.5
                h = s * r ** 0.5
                rows.append((-w / 2, -h / 2, w / 2, h / 2))
        return torch.tensor(rows, dtype=torch.float32)

    def grid(self, feat_h: int, feat_w: int) -> torch.Tensor:
        """(feat_h * feat_w * A, 4) anchors in image pixels."""
        ys = torch.arange(feat_h, dtype=torch.float32) * self.stride + self.offset
        xs = torch.arange(feat_w, dtype=torch.float32) * self.stride + self.offset
        cy, cx = torch.meshgrid(ys, xs, indexing="ij")
        centres = torch.stack((cx, cy, cx, cy), dim=-1).reshape(-1, 1, 4)
        return (centres + self.cell_anchors()[None]).reshape(-1, 4)
