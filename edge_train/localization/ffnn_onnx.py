"""The paper's FFNN as one ONNX graph: raw 72-value detector summary in, (latitude deg,
longitude deg, magnetic compass deg) out, with both mapminmax scalings inside the graph."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .ffnn import FFNN, MapMinMax


def export_ffnn(net: FFNN, x_scale: MapMinMax, t_scale: MapMinMax, path, opset: int = 17) -> Path:
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    w1, b1, w2, b2 = net.unpack(net.w)
    f32 = np.float32
    inits = [
        numpy_helper.from_array(x_scale.xmin.astype(f32), "x_min"),
        numpy_helper.from_array(x_scale.gain.astype(f32), "x_gain"),
        numpy_helper.from_array(np.array(x_scale.ymin, f32), "y_min"),
        numpy_helper.from_array(w1.T.astype(f32), "w1"),
        numpy_helper.from_array(b1.astype(f32), "b1"),
        numpy_helper.from_array(w2.T.astype(f32), "w2"),
        numpy_helper.from_array(b2.astype(f32), "b2"),
        numpy_helper.from_array(np.array(-1.0, f32), "lo"),
        numpy_helper.from_array(np.array(1.0, f32), "hi"),
        numpy_helper.from_array((1.0 / t_scale.gain).astype(f32), "t_inv_gain"),
        numpy_helper.from_array(t_scale.xmin.astype(f32), "t_min"),
        numpy_helper.from_array(np.array(t_scale.ymin, f32), "t_ymin"),
    ]
    nodes = [
        helper.make_node("Sub", ["boxes", "x_min"], ["x0"]),
        helper.make_node("Mul", ["x0", "x_gain"], ["x1"]),
        helper.make_node("Add", ["x1", "y_min"], ["x"]),                 # mapminmax
        helper.make_node("MatMul", ["x", "w1"], ["h0"]),
        helper.make_node("Add", ["h0", "b1"], ["h1"]),
        helper.make_node("Clip", ["h1", "lo", "hi"], ["h"]),              # satlins
        helper.make_node("MatMul", ["h", "w2"], ["y0"]),
        helper.make_node("Add", ["y0", "b2"], ["y1"]),
        helper.make_node("Clip", ["y1", "lo", "hi"], ["y"]),
        helper.make_node("Sub", ["y", "t_ymin"], ["t0"]),
        helper.make_node("Mul", ["t0", "t_inv_gain"], ["t1"]),
        helper.make_node("Add", ["t1", "t_min"], ["estimate"]),           # mapminmax reverse
    ]
    graph = helper.make_graph(
        nodes, "paper_ffnn",
        [helper.make_tensor_value_info("boxes", TensorProto.FLOAT, ["n", net.i])],
        [helper.make_tensor_value_info("estimate", TensorProto.FLOAT, ["n", net.o])], inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", opset)], producer_name="edge")
    onnx.checker.check_model(model)
    path = Path(path)
    onnx.save(model, str(path))
    return path
