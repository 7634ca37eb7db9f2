"""Box regression targets: (dx, dy, dw, dh) of the original R-CNN, scaled by weights."""

from __future__ import annotations

import math

import torch

# exp() of a log-scale larger than this would be a box 1000x its anchor: clamp it.
DW_CLAMP = math.log(1000.0 / 16)


class BoxCoder:
    """Encodes boxes against reference boxes and decodes deltas back. ``weights`` (wx, wy, ww,
    wh) scale the targets: (1, 1, 1, 1) for the RPN, (10, 10, 5, 5) for the box head."""

    def __init__(self, weights=(1.0, 1.0, 1.0, 1.0)):
        self.weights = tuple(float(w) for w in weights)

    def encode(self, boxes: torch.Tensor, reference: torch.Tensor) -> torch.Tensor:
        """Deltas (N, 4) that take ``reference`` (N, 4) to ``boxes`` (N, 4)."""
        wx, wy, ww, wh = self.weights
        rw = reference[:, 2] - reference[:, 0]
        rh = reference[:, 3] - reference[:, 1]
        rx = reference[:, 0] + 0.5 * rw
        ry = reference[:, 1] + 0.5 * rh
        bw = boxes[:, 2] - boxes[:, 0]
        bh = boxes[:, 3] - boxes[:, 1]
        bx = boxes[:, 0] + 0.5 * bw
        by = boxes[:, 1] + 0.5 * bh
        return torch.stack((wx * (bx - rx) / rw, wy * (by - ry) / rh,
                            ww * torch.log(bw / rw), wh * torch.log(bh / rh)), dim=1)

    def decode(self, deltas: torch.Tensor, reference: torch.Tensor) -> torch.Tensor:
        """Boxes (N, K, 4) from deltas (N, 4K) against ``reference`` (N, 4)."""
        wx, wy, ww, wh = self.weights
        n = reference.shape[0]
        d = deltas.reshape(n, -1, 4)
        rw = (reference[:, 2] - reference[:, 0])[:, None]
        rh = (reference[:, 3] - reference[:, 1])[:, None]
        rx = reference[:, 0][:, None] + 0.5 * rw
        ry = reference[:, 1][:, None] + 0.5 * rh
        cx = d[..., 0] / wx * rw + rx
        cy = d[..., 1] / wy * rh + ry
        w = torch.exp((d[..., 2] / ww).clamp(max=DW_CLAMP)) * rw
        h = torch.exp((d[..., 3] / wh).clamp(max=DW_CLAMP)) * rh
        return torch.stack((cx - 0.5 * w, cy - 0.5 * h, cx + 0.5 * w, cy + 0.5 * h), dim=-1)
