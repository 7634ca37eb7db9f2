"""The Fast R-CNN head: RoI features -> two fully connected layers -> class scores (K objects +
background) and class-specific box deltas; its loss and its post-processing."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from .box_coder import BoxCoder
from .box_ops import box_iou, clip_boxes
from .matcher import Matcher, sample_balanced
from .nms import batched_nms
from .roi_ops import roi_align, roi_pool


class RoIHeads(nn.Module):
    """``pooling`` is "align" (average of bilinear samples) or "max" (RoI pooling)."""

    def __init__(self, in_channels: int, num_classes: int, spatial_scale: float, *, offset: float = 0.5,
                 pooling="align",
                 output_size=7, sampling=2, fc=256, batch_per_image=128, positive_fraction=0.25,
                 fg_iou=0.5, score_threshold=0.05, nms_threshold=0.5, max_detections=100):
        super().__init__()
        if pooling not in ("align", "max"):
            raise ValueError(f"pooling must be 'align' or 'max', not {pooling!r}")
        self.num_classes = num_classes
        self.spatial_scale = spatial_scale
        self.offset = offset                     # px, the centre of feature cell 0
        self.pooling, self.output_size, self.sampling = pooling, output_size, sampling
        self.fc1 = nn.Linear(in_channels * output_size * output_size, fc)
        self.fc2 = nn.Linear(fc, fc)
        self.cls_score = nn.Linear(fc, num_classes + 1)
        self.bbox_pred = nn.Linear(fc, 4 * num_classes)
        nn.init.normal_(self.cls_score.weight, std=0.01)
        nn.init.normal_(self.bbox_pred.weight, std=0.001)
        nn.init.zeros_(self.cls_score.bias)
        nn.init.zeros_(self.bbox_pred.bias)
        self.coder = BoxCoder((10.0, 10.0, 5.0, 5.0))
        self.matcher = Matcher(fg_iou, fg_iou, allow_low_quality=False)
        self.batch_per_image, self.positive_fraction = batch_per_image, positive_fraction
        self.score_threshold, self.nms_threshold, self.max_detections = score_threshold, nms_threshold, max_detections

    def head(self, features: torch.Tensor, rois: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Class logits (N, K+1) and deltas (N, 4K) for ``rois`` (N, 4) of one image (1, C, h, w)."""
        pool = roi_align if self.pooling == "align" else roi_pool
        x = pool(features, rois, self.output_size, self.sampling, self.spatial_scale, self.offset).flatten(1)
        x = F.relu(self.fc1(x))
        x = F.relu(self.fc2(x))
        return self.cls_score(x), self.bbox_pred(x)

    def loss(self, features: torch.Tensor, proposals: list[torch.Tensor], targets) -> dict[str, torch.Tensor]:
        """Cross-entropy over 128 sampled RoIs per image (a quarter foreground, IoU >= 0.5; ground
        truth added to the proposals) and smooth L1 (beta 1/9) on the foreground's own class."""
        cls_terms, box_terms, count = [], [], 0
        for b, (props, target) in enumerate(zip(proposals, targets)):
            gt, gt_labels = target["boxes"], target["labels"]
            rois = torch.cat((props, gt)) if gt.numel() else props
            matches = self.matcher(box_iou(gt, rois)) if gt.numel() else torch.full((rois.shape[0],), -1)
            labels = torch.zeros(rois.shape[0], dtype=torch.int64)
            fg = matches >= 0
            labels[fg] = gt_labels[matches[fg]]
            pos, neg = sample_balanced(labels, self.batch_per_image, self.positive_fraction)
            sampled = torch.cat((pos, neg))
            count += sampled.numel()
            logits, deltas = self.head(features[b:b + 1], rois[sampled])
            cls_terms.append(F.cross_entropy(logits, labels[sampled], reduction="sum"))
            n_pos = pos.numel()
            if n_pos:
                cls_idx = labels[pos] - 1
                d = deltas[:n_pos].reshape(n_pos, -1, 4)[torch.arange(n_pos), cls_idx]
                target_deltas = self.coder.encode(gt[matches[pos]], rois[pos])
                box_terms.append(F.smooth_l1_loss(d, target_deltas, beta=1.0 / 9, reduction="sum"))
        n = max(count, 1)
        zero = features.sum() * 0.0
        return {"roi_class": sum(cls_terms, zero) / n, "roi_box": sum(box_terms, zero) / n}

    def postprocess(self, rois: torch.Tensor, probs: torch.Tensor, deltas: torch.Tensor,
                    image_size: tuple[int, int]) -> dict[str, torch.Tensor]:
        """Detections of one image: boxes (D, 4), scores (D,), labels (D,) in 1..K; per class,
        scores above the threshold, clipped, NMS, then the best ``max_detections`` overall."""
        width, height = image_size
        boxes = clip_boxes(self.coder.decode(deltas, rois), width, height)      # (N, K, 4)
        scores = probs[:, 1:]                                                   # (N, K)
        labels = torch.arange(1, self.num_classes + 1).expand_as(scores)
        boxes, scores, labels = boxes.reshape(-1, 4), scores.reshape(-1), labels.reshape(-1)
        keep = scores > self.score_threshold
        wh = boxes[:, 2:] - boxes[:, :2]
        keep &= (wh > 1e-2).all(dim=1)
        boxes, scores, labels = boxes[keep], scores[keep], labels[keep]
        kept = batched_nms(boxes, scores, labels, self.nms_threshold, self.max_detections)
        return {"boxes": boxes[kept], "scores": scores[kept], "labels": labels[kept]}
