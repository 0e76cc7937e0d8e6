"""Identification: the identification Jacobian, identifiability and base sets, the calibration
problem, the datum and the measurement frames, robust losses, priors, and the measurement
contract."""
