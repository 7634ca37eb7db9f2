"""Camera calibration (OpenCV) and its report."""
