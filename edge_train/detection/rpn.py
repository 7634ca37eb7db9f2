"""The region proposal network: a small convolutional head over the shared features that scores
anchors as object / background and regresses them to boxes (Ren et al. 2015)."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from .anchors import AnchorGenerator
from .box_coder import BoxCoder
from .box_ops import box_iou, clip_boxes
from .matcher import BELOW_LOW, BETWEEN, Matcher, sample_balanced
from .nms import nms


class RPNHead(nn.Module):
    """3x3 convolution + ReLU, then 1x1 convolutions for A objectness logits and 4A deltas."""

    def __init__(self, in_channels: int, mid_channels: int, num_anchors: int):
        super().__init__()
        self.conv = nn.Conv2d(in_channels, mid_channels, 3, padding=1)
        self.cls_logits = nn.Conv2d(mid_channels, num_anchors, 1)
        self.bbox_pred = nn.Conv2d(mid_channels, 4 * num_anchors, 1)
        for layer in (self.conv, self.cls_logits, self.bbox_pred):
            nn.init.normal_(layer.weight, std=0.01)
            nn.init.zeros_(layer.bias)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        t = F.relu(self.conv(x))
        return self.cls_logits(t), self.bbox_pred(t)


class RegionProposalNetwork(nn.Module):
    """Anchors, their scores and deltas -> proposals (decode, clip, top-k, NMS), and in training
    the RPN loss: 256 anchors sampled per image, half positive (IoU >= 0.7, or the best anchor of
    an object), negatives IoU < 0.3; binary cross-entropy and smooth L1 (beta 1/9)."""

    def __init__(self, head: RPNHead, anchors: AnchorGenerator, *, pre_nms_train=2000, post_nms_train=300,
                 pre_nms_test=1000, post_nms_test=64, nms_threshold=0.7, batch_per_image=256,
                 positive_fraction=0.5, fg_iou=0.7, bg_iou=0.3):
        super().__init__()
        self.head = head
        self.anchor_generator = anchors
        self.coder = BoxCoder((1.0, 1.0, 1.0, 1.0))
        self.matcher = Matcher(fg_iou, bg_iou, allow_low_quality=True)
        self.pre_nms = {True: pre_nms_train, False: pre_nms_test}
        self.post_nms = {True: post_nms_train, False: post_nms_test}
        self.nms_threshold = nms_threshold
        self.batch_per_image = batch_per_image
        self.positive_fraction = positive_fraction
        self._anchor_cache: dict[tuple[int, int], torch.Tensor] = {}

    def anchors(self, feat_h: int, feat_w: int) -> torch.Tensor:
        key = (feat_h, feat_w)
        if key not in self._anchor_cache:
            self._anchor_cache[key] = self.anchor_generator.grid(feat_h, feat_w)
        return self._anchor_cache[key]

    @staticmethod
    def flatten(objectness: torch.Tensor, deltas: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, A, h, w), (B, 4A, h, w) -> (B, h*w*A), (B, h*w*A, 4) in the anchors' order."""
        b, a, h, w = objectness.shape
        obj = objectness.permute(0, 2, 3, 1).reshape(b, -1)
        reg = deltas.reshape(b, a, 4, h, w).permute(0, 3, 4, 1, 2).reshape(b, -1, 4)
        return obj, reg

    def propose_one(self, obj: torch.Tensor, reg: torch.Tensor, anchors: torch.Tensor,
                    image_size: tuple[int, int]) -> torch.Tensor:
        """Proposals (P, 4) for one image from its flattened scores (M,) and deltas (M, 4)."""
        width, height = image_size
        k = min(self.pre_nms[self.training], obj.shape[0])
        top, idx = obj.topk(k)
        boxes = self.coder.decode(reg[idx], anchors[idx]).reshape(-1, 4)
        boxes = clip_boxes(boxes, width, height)
        keep = nms(boxes, top, self.nms_threshold, self.post_nms[self.training])
        return boxes[keep]

    def forward(self, features: torch.Tensor, image_size: tuple[int, int], targets=None):
        """Proposals (a list of (P, 4), detached) and the loss dict (empty without targets)."""
        objectness, deltas = self.head(features)
        anchors = self.anchors(features.shape[-2], features.shape[-1])
        obj, reg = self.flatten(objectness, deltas)
        with torch.no_grad():
            proposals = [self.propose_one(obj[b].detach(), reg[b].detach(), anchors, image_size)
                         for b in range(obj.shape[0])]
        losses = {}
        if targets is not None:
            losses = self.loss(obj, reg, anchors, targets)
        return proposals, losses

    def loss(self, obj, reg, anchors, targets) -> dict[str, torch.Tensor]:
        cls_terms, box_terms, count = [], [], 0
        for b, target in enumerate(targets):
            gt = target["boxes"]
            matches = self.matcher(box_iou(gt, anchors))
            labels = torch.zeros_like(matches, dtype=torch.float32)
            labels[matches >= 0] = 1.0
            labels[matches == BETWEEN] = -1.0
            labels[matches == BELOW_LOW] = 0.0
            pos, neg = sample_balanced(labels, self.batch_per_image, self.positive_fraction)
            sampled = torch.cat((pos, neg))
            count += sampled.numel()
            cls_terms.append(F.binary_cross_entropy_with_logits(obj[b, sampled], labels[sampled], reduction="sum"))
            if pos.numel():
                target_deltas = self.coder.encode(gt[matches[pos]], anchors[pos])
                box_terms.append(F.smooth_l1_loss(reg[b, pos], target_deltas, beta=1.0 / 9, reduction="sum"))
        n = max(count, 1)
        zero = obj.sum() * 0.0
        return {"rpn_objectness": sum(cls_terms, zero) / n, "rpn_box": sum(box_terms, zero) / n}
