"""Measurement: the measurement models (the pose, instruments with unknowns of their own),
calibration data, what a model predicts an instrument reads, simulation, and the quick part of
the measurement contract."""
