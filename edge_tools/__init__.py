"""The tools beside the robot's runtime: evaluation, metrics, reports and plots, importers.

Nothing in ``edge/`` (the runtime) or ``firmware_bridge/`` imports this package; it needs the
``tools`` extra (matplotlib, pillow) for its plots and importers.
"""
