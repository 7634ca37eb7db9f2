"""The composed detector and its presets."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import torch
from torch import nn

from .anchors import AnchorGenerator
from .backbones import EdgeBackbone, PaperBackbone
from .roi_heads import RoIHeads
from .rpn import RegionProposalNetwork, RPNHead


@dataclass
class DetectorConfig:
    """Everything needed to rebuild a detector; stored in checkpoints and the model manifest."""

    preset: str
    classes: list[str]
    width: int = 320                       # input, px
    height: int = 240
    mean: list[float] = field(default_factory=lambda: [0.5, 0.5, 0.5])   # RGB, after /255
    std: list[float] = field(default_factory=lambda: [0.25, 0.25, 0.25])
    anchor_sizes: list[float] = field(default_factory=lambda: [8, 16, 32, 64, 128, 256])
    anchor_ratios: list[float] = field(default_factory=lambda: [0.5, 1.0, 2.0])
    rpn_channels: int = 64
    pooling: str = "align"
    fc: int = 256
    pre_nms_test: int = 1000
    post_nms_test: int = 64
    pre_nms_train: int = 2000
    post_nms_train: int = 300
    backbone_width: int = 64

    def to_dict(self) -> dict:
        return asdict(self)


def preset_config(preset: str, classes: list[str], width: int = 320, height: int = 240) -> DetectorConfig:
    """``paper``: the paper's backbone at full resolution, RoI (max) pooling, 300 proposals;
    ``edge``: the strided backbone with a top-down path, RoI align, 64 proposals."""
    if preset == "paper":
        return DetectorConfig("paper", list(classes), width, height, rpn_channels=64, pooling="max",
                              pre_nms_test=3000, post_nms_test=300, pre_nms_train=3000, post_nms_train=300)
    if preset == "edge":
        return DetectorConfig("edge", list(classes), width, height)
    raise ValueError(f"unknown preset {preset!r} (paper or edge)")


class FasterRCNN(nn.Module):
    """Backbone -> RPN -> RoI heads over images normalised as the config says."""

    def __init__(self, config: DetectorConfig):
        super().__init__()
        self.config = config
        self.backbone = PaperBackbone() if config.preset == "paper" else EdgeBackbone(config.backbone_width)
        stride = self.backbone.stride
        anchors = AnchorGenerator(config.anchor_sizes, config.anchor_ratios, stride, self.backbone.anchor_offset)
        head = RPNHead(self.backbone.out_channels, config.rpn_channels, anchors.num_per_location)
        self.rpn = RegionProposalNetwork(head, anchors, pre_nms_train=config.pre_nms_train,
                                         post_nms_train=config.post_nms_train,
                                         pre_nms_test=config.pre_nms_test, post_nms_test=config.post_nms_test)
        self.roi_heads = RoIHeads(self.backbone.out_channels, len(config.classes), 1.0 / stride,
                                  offset=self.backbone.anchor_offset, pooling=config.pooling, fc=config.fc)

    @property
    def image_size(self) -> tuple[int, int]:
        return self.config.width, self.config.height

    def forward(self, images: torch.Tensor, targets=None, *, proposals=None, rpn_loss=True, roi_loss=True):
        """Training (targets given): the loss dict; the RPN's loss when ``rpn_loss``, the RoI
        heads' when ``roi_loss`` (on ``proposals`` when given, else the model's own).
        Inference: a list of detection dicts, one per image."""
        features = self.backbone(images)
        own, losses = self.rpn(features, self.image_size, targets if (targets is not None and rpn_loss) else None)
        props = own if proposals is None else proposals
        if targets is not None:
            if roi_loss:
                losses.update(self.roi_heads.loss(features, props, targets))
            return losses
        out = []
        for b, rois in enumerate(props):
            logits, deltas = self.roi_heads.head(features[b:b + 1], rois)
            out.append(self.roi_heads.postprocess(rois, logits.softmax(dim=1), deltas, self.image_size))
        return out

    @torch.no_grad()
    def propose(self, images: torch.Tensor) -> list[torch.Tensor]:
        """The RPN's proposals alone (for the alternating steps)."""
        return self.rpn(self.backbone(images), self.image_size)[0]


class ExportGraph(nn.Module):
    """One normalised image (1, 3, H, W) -> proposals (P, 4) px, class probabilities (P, K+1)
    (background first) and class-specific deltas (P, 4K) against the proposals; what the ONNX
    file holds. The runtime decodes the deltas, thresholds and runs per-class NMS."""

    def __init__(self, model: FasterRCNN):
        super().__init__()
        self.model = model

    def forward(self, image: torch.Tensor):
        m = self.model
        features = m.backbone(image)
        objectness, deltas = m.rpn.head(features)
        anchors = m.rpn.anchors(features.shape[-2], features.shape[-1])
        obj, reg = m.rpn.flatten(objectness, deltas)
        rois = m.rpn.propose_one(obj[0], reg[0], anchors, m.image_size)
        logits, box_deltas = m.roi_heads.head(features, rois)
        return rois, logits.softmax(dim=1), box_deltas
