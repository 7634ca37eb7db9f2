"""Training code for edge's models (optional extra ``train``: torch 2.13 CPU).

The runtime in ``edge/`` never imports this package or torch; it runs the exported ONNX
graphs with onnxruntime alone.
"""
