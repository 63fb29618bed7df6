"""Images with the simulator's ground-truth labels: the capture sessions (sessions) and the hard examples for the
second classifier round (mining)."""
