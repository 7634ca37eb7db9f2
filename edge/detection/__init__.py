"""Landmark detection at run time (no torch): preprocessing, the onnxruntime detector, decoding
and NMS, the selection the localizer takes, the manifest. Data sets, metrics and the Table 1
evaluation are tools: :mod:`edge_tools.detection`."""
