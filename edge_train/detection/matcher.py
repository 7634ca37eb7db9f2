"""Matching predictions to ground truth by IoU, and balanced sampling of the matches."""

from __future__ import annotations

import torch

BELOW_LOW = -1      # background
BETWEEN = -2        # ignored


class Matcher:
    """For each of M predictions, the index of its best ground-truth box (of N), or BELOW_LOW
    where the best IoU < ``low``, or BETWEEN where ``low <= IoU < high``. With
    ``allow_low_quality``, each ground-truth box also keeps the predictions that overlap it
    best even below ``high`` (so that every object gets an anchor)."""

    def __init__(self, high: float, low: float, allow_low_quality: bool = False):
        if low > high:
            raise ValueError("low must not exceed high")
        self.high, self.low, self.allow_low_quality = high, low, allow_low_quality

    def __call__(self, iou: torch.Tensor) -> torch.Tensor:
        """``iou`` is (N ground truth, M predictions); returns (M,) int64."""
        if iou.numel() == 0 or iou.shape[0] == 0:
            return torch.full((iou.shape[1],), BELOW_LOW, dtype=torch.int64)
        best, idx = iou.max(dim=0)
        matches = idx.clone()
        matches[best < self.high] = BETWEEN
        matches[best < self.low] = BELOW_LOW
        if self.allow_low_quality:
            best_per_gt = iou.max(dim=1, keepdim=True).values
            gt_i, pred_i = torch.nonzero((iou == best_per_gt) & (best_per_gt > 0), as_tuple=True)
            matches[pred_i] = idx[pred_i]
        return matches


def sample_balanced(labels: torch.Tensor, batch: int, positive_fraction: float,
                    generator: torch.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Indices of up to ``batch`` samples, at most ``positive_fraction`` of them positive
    (``labels >= 1``), the rest negative (``labels == 0``); ignored ones (< 0) never sampled."""
    pos = torch.nonzero(labels >= 1).flatten()
    neg = torch.nonzero(labels == 0).flatten()
    n_pos = min(int(batch * positive_fraction), pos.numel())
    n_neg = min(batch - n_pos, neg.numel())
    pos = pos[torch.randperm(pos.numel(), generator=generator)[:n_pos]]
    neg = neg[torch.randperm(neg.numel(), generator=generator)[:n_neg]]
    return pos, neg
