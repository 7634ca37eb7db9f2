"""Landmark detection at run time: data sets, preprocessing, the onnxruntime detector, the
selection the localizer takes, and the evaluation of Table 1. No torch here."""
