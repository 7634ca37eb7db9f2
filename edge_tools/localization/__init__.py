"""Localization tools: geotagged data sets, Table 2 metrics, evaluation and plots."""
