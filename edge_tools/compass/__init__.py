"""Compass tools: pictures of a calibration and of a replayed heading."""
