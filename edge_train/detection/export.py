"""Export to ONNX (fp32), static int8 quantisation (QDQ, calibrated on training images), MAC
counts, and the parity check between torch and onnxruntime."""

from __future__ import annotations

import copy
import warnings
from pathlib import Path

import cv2
import numpy as np
import torch
from torch import nn

from edge.detection.preprocess import letterbox, normalise

from .backbones import fold_batchnorm
from .model import DetectorConfig, ExportGraph, FasterRCNN

OPSET = 17
INPUT = "image"
OUTPUTS = ("rois", "class_probs", "box_deltas")


def load_checkpoint(path) -> FasterRCNN:
    """The final detector of a training checkpoint (eval mode)."""
    state = torch.load(path, map_location="cpu", weights_only=False)
    model = FasterRCNN(DetectorConfig(**state["detector"]))
    model.load_state_dict(state["models"]["B"])
    return model.eval()


def export_onnx(model: FasterRCNN, path) -> Path:
    """Writes the fp32 graph: ``image`` (1, 3, H, W) normalised -> rois (P, 4) px,
    class_probs (P, K+1), box_deltas (P, 4K). Batch norm is folded into the convolutions."""
    m = fold_batchnorm(copy.deepcopy(model).eval())
    graph = ExportGraph(m).eval()
    x = torch.zeros(1, 3, model.config.height, model.config.width)
    path = Path(path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(graph, (x,), str(path), dynamo=False, opset_version=OPSET, input_names=[INPUT],
                          output_names=list(OUTPUTS), do_constant_folding=True,
                          dynamic_axes={n: {0: "proposals"} for n in OUTPUTS})
    return path


def count_macs(model: FasterRCNN) -> dict:
    """Multiply-accumulates of one frame: the convolutions, and the RoI head per proposal and
    at the most proposals the model keeps (``post_nms_test``)."""
    conv, fc = [0], [0]

    def conv_hook(mod: nn.Conv2d, inp, out):
        k = mod.kernel_size[0] * mod.kernel_size[1] * mod.in_channels // mod.groups
        conv[0] += out.numel() * k

    def fc_hook(mod: nn.Linear, inp, out):
        fc[0] += mod.in_features * mod.out_features

    hooks = []
    for mod in model.modules():
        if isinstance(mod, nn.Conv2d):
            hooks.append(mod.register_forward_hook(conv_hook))
        elif isinstance(mod, nn.Linear):
            hooks.append(mod.register_forward_hook(fc_hook))
    m = model.eval()
    with torch.no_grad():
        f = m.backbone(torch.zeros(1, 3, m.config.height, m.config.width))
        m.rpn.head(f)
        m.roi_heads.head(f, torch.tensor([[0.0, 0.0, 16.0, 16.0]]))
    for h in hooks:
        h.remove()
    per_roi = fc[0]
    n = m.config.post_nms_test
    return {"conv": int(conv[0]), "roi_head_per_proposal": int(per_roi), "max_proposals": n,
            "total_at_max_proposals": int(conv[0] + per_roi * n)}


class _Calibration:
    """Feeds normalised training images to the quantiser's calibration."""

    def __init__(self, images: list[Path], config: DetectorConfig):
        self.images, self.config, self.i = list(images), config, 0

    def get_next(self):
        if self.i >= len(self.images):
            return None
        bgr = cv2.imread(str(self.images[self.i]), cv2.IMREAD_COLOR)
        if bgr is None:
            raise OSError(f"{self.images[self.i]}: cannot read the calibration image")
        self.i += 1
        rgb, _ = letterbox(bgr, self.config.width, self.config.height)
        return {INPUT: normalise(rgb, self.config.mean, self.config.std)}

    def rewind(self):
        self.i = 0


QUANTISED_OPS = {"Conv", "Gemm", "Relu", "MaxPool", "Add", "Resize"}
PREDICTORS = ("cls_logits", "bbox_pred", "cls_score")


def quantised_nodes(model) -> list[str]:
    """The backbone's nodes, the RPN's 3x3 convolution and the RoI head's hidden layers (with
    the ReLUs that follow them): everything between the image and the predictors. Proposal
    decoding, NMS, RoI sampling and the predictors stay fp32."""
    chosen, produced_by = [], {}
    for node in model.graph.node:
        for out in node.output:
            produced_by[out] = node
    for node in model.graph.node:
        if node.op_type not in QUANTISED_OPS or any(p in node.name for p in PREDICTORS):
            continue
        in_backbone = node.name.startswith("/backbone/")
        hidden = node.op_type in ("Conv", "Gemm") and ("/head/conv" in node.name or node.name.startswith(("/fc1/", "/fc2/")))
        after = node.op_type == "Relu" and produced_by.get(node.input[0]) is not None and \
            produced_by[node.input[0]].name in chosen
        if in_backbone or hidden or after:
            chosen.append(node.name)
    return chosen


def quantise(fp32_path, int8_path, calibration_images: list[Path], config: DetectorConfig) -> Path:
    """Static int8 QDQ: per-channel int8 weights, uint8 activations with min-max ranges from the
    calibration images. Convolutions and the head's hidden layers are quantised; the predictors
    (RPN scores and deltas, class scores, box deltas) stay fp32, since they set box precision
    and cost almost nothing."""
    import onnx
    from onnxruntime.quantization import CalibrationMethod, QuantFormat, QuantType, quantize_static

    model = onnx.load(str(fp32_path))
    chosen = quantised_nodes(model)
    from onnxruntime.quantization import CalibrationDataReader

    reader = _Calibration(calibration_images, config)

    class DataReader(CalibrationDataReader):
        def get_next(self):
            return reader.get_next()

        def rewind(self):
            reader.rewind()

    quantize_static(str(fp32_path), str(int8_path), DataReader(), quant_format=QuantFormat.QDQ,
                    per_channel=True, activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8,
                    op_types_to_quantize=sorted(QUANTISED_OPS), nodes_to_quantize=chosen,
                    calibrate_method=CalibrationMethod.MinMax)
    return Path(int8_path)
