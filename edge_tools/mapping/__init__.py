"""``edge map build``: survey drives to a map folder (keyframes, place database, landmark map,
footprint, report)."""
