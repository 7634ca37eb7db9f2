"""Session tools: a recorded session's GPS and compass against its truth."""
