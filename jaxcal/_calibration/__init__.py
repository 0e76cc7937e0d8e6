"""Calibration: the solvers (LS, RE, TSVD as one formula with three filter-factor sets), method
names, the identification loop, batches, the rules choosing the parameter, stages, uncertainty
and `calibrate`."""
