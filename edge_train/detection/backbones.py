"""Feature extractors. Each has ``out_channels``, ``stride`` (px per feature cell) and
``anchor_offset`` (px, the centre of feature cell 0)."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


class PaperBackbone(nn.Module):
    """The paper's CNN: conv 3x3/1 (48) + ReLU, conv 3x3/1 (96) + ReLU, max pool 2x2/1, over the
    whole image. Padding 1 keeps the convolutions at full resolution; the pool takes one row and
    column off, so cell j covers pixels j and j + 1 (centre j + 1)."""

    out_channels = 96
    stride = 1
    anchor_offset = 1.0

    def __init__(self):
        super().__init__()
        self.conv1 = nn.Conv2d(3, 48, 3, stride=1, padding=1)
        self.conv2 = nn.Conv2d(48, 96, 3, stride=1, padding=1)
        self.pool = nn.MaxPool2d(2, stride=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.pool(F.relu(self.conv2(F.relu(self.conv1(x)))))


def conv_bn(cin: int, cout: int, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, 3, stride=stride, padding=1, bias=False),
                         nn.BatchNorm2d(cout), nn.ReLU(inplace=True))


class EdgeBackbone(nn.Module):
    """A strided backbone down to 1/16 with a top-down path back to 1/4 (as in a feature
    pyramid, one level): deep context for large landmarks, 4 px cells for small ones. Two
    3x3 stride-2 convolutions with padding 1 centre cell j on pixel 4j (continuous 4j + 0.5)."""

    stride = 4
    anchor_offset = 0.5

    def __init__(self, width: int = 64):
        super().__init__()
        self.out_channels = width
        self.stem = nn.Sequential(conv_bn(3, 24, 2), conv_bn(24, 48, 2), conv_bn(48, 48))       # 1/4
        self.stage8 = nn.Sequential(conv_bn(48, 96, 2), conv_bn(96, 128))                      # 1/8
        self.stage16 = nn.Sequential(conv_bn(128, 128, 2), conv_bn(128, 128))                  # 1/16
        self.lat4 = nn.Conv2d(48, width, 1)
        self.lat8 = nn.Conv2d(128, width, 1)
        self.lat16 = nn.Conv2d(128, width, 1)
        self.smooth = conv_bn(width, width)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        c4 = self.stem(x)
        c8 = self.stage8(c4)
        c16 = self.stage16(c8)
        p = self.lat16(c16)
        p = self.lat8(c8) + F.interpolate(p, size=c8.shape[-2:], mode="nearest")
        p = self.lat4(c4) + F.interpolate(p, size=c4.shape[-2:], mode="nearest")
        return self.smooth(p)


def fold_batchnorm(module: nn.Module) -> nn.Module:
    """Folds every BatchNorm2d that follows a Conv2d in an nn.Sequential into the convolution
    (eval-mode statistics), in place; for export."""
    for child in module.children():
        fold_batchnorm(child)
    if isinstance(module, nn.Sequential):
        layers = list(module)
        for i in range(len(layers) - 1):
            conv, bn = layers[i], layers[i + 1]
            if isinstance(conv, nn.Conv2d) and isinstance(bn, nn.BatchNorm2d):
                scale = bn.weight / torch.sqrt(bn.running_var + bn.eps)
                fused = nn.Conv2d(conv.in_channels, conv.out_channels, conv.kernel_size, conv.stride,
                                  conv.padding, conv.dilation, conv.groups, bias=True)
                with torch.no_grad():
                    fused.weight.copy_(conv.weight * scale[:, None, None, None])
                    bias = conv.bias if conv.bias is not None else torch.zeros_like(bn.running_mean)
                    fused.bias.copy_((bias - bn.running_mean) * scale + bn.bias)
                module[i] = fused
                module[i + 1] = nn.Identity()
    return module
