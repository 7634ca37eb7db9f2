"""Detection tools: data sets (simulator, Pascal VOC), AP metrics, Table 1 evaluation, plots."""
