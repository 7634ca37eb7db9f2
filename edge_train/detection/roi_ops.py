"""RoI align and RoI (max) pooling, written with ``grid_sample`` so that they export to ONNX
(``GridSample``) and run in onnxruntime without custom operators.

Both sample each of the ``output x output`` bins of a region on a ``sampling x sampling`` grid
of bilinearly interpolated points (no rounding of the region to feature cells): RoI align
averages the samples of a bin (He et al., Mask R-CNN), RoI pooling takes their maximum (the
max of Fast R-CNN's RoI pooling, without its coordinate quantisation).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F


def _sample(features: torch.Tensor, rois: torch.Tensor, output: int, sampling: int,
            spatial_scale: float, offset: float | None) -> torch.Tensor:
    """Samples (N, C, output, sampling, output, sampling) of ``features`` (1, C, H, W) at
    ``rois`` (N, 4) in image pixels; ``spatial_scale`` = feature cells per pixel, ``offset`` =
    the pixel position of cell 0's centre (default: half a cell). Outside the map, the border
    cells' values are used."""
    _, c, h, w = features.shape
    n = rois.shape[0]
    steps = (torch.arange(output * sampling, dtype=features.dtype) + 0.5) / (output * sampling)
    shift = 0.5 if offset is None else offset * spatial_scale      # cell 0's centre, in cells
    x1, y1, x2, y2 = (rois[:, k:k + 1] * spatial_scale for k in range(4))
    xs = x1 + (x2 - x1) * steps[None] - shift                          # (N, P*S), cell-centre units
    ys = y1 + (y2 - y1) * steps[None] - shift
    # grid_sample(align_corners=False): cell j's centre is at (2j + 1) / W - 1.
    gx = (2.0 * xs + 1.0) / w - 1.0
    gy = (2.0 * ys + 1.0) / h - 1.0
    # Border padding, written as a clamp to the edge cells' centres and zero padding: the same
    # values, and onnxruntime's GridSample is several times faster with zeros than with border.
    gx = gx.clamp(-1.0 + 1.0 / w, 1.0 - 1.0 / w)
    gy = gy.clamp(-1.0 + 1.0 / h, 1.0 - 1.0 / h)
    ps = output * sampling
    grid = torch.stack((gx[:, None, :].expand(n, ps, ps), gy[:, :, None].expand(n, ps, ps)), dim=-1)
    grid = grid.reshape(1, n * ps, ps, 2)
    out = F.grid_sample(features, grid, mode="bilinear", padding_mode="zeros", align_corners=False)
    return out.reshape(c, n, output, sampling, output, sampling).permute(1, 0, 2, 3, 4, 5)


def roi_align(features: torch.Tensor, rois: torch.Tensor, output: int = 7, sampling: int = 2,
              spatial_scale: float = 1.0, offset: float | None = None) -> torch.Tensor:
    """(N, C, output, output): the mean of each bin's samples."""
    return _sample(features, rois, output, sampling, spatial_scale, offset).mean(dim=(3, 5))


def roi_pool(features: torch.Tensor, rois: torch.Tensor, output: int = 7, sampling: int = 2,
             spatial_scale: float = 1.0, offset: float | None = None) -> torch.Tensor:
    """(N, C, output, output): the maximum of each bin's samples."""
    s = _sample(features, rois, output, sampling, spatial_scale, offset)
    return s.amax(dim=(3, 5))
