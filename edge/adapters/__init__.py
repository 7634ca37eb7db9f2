"""Per-sensor adapters: raw input (a receiver's epoch, a compass sample, a vision estimate) to
frozen, timestamped :class:`~edge.fusion.measurements.Measurement` objects in the filter's
frame, with the time-of-validity and declination rules in one place each."""
