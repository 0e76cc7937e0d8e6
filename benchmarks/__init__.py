"""Benchmarks of jaxcal against what a competent user writes today in NumPy/SciPy.

Run ``python -m benchmarks`` (``--help`` for the options). The modules, one concept each:

- :mod:`benchmarks.baseline`: the 3-PRS calibration written independently in NumPy/SciPy
  (Newton forward kinematics, finite-difference identification Jacobian, LS/RE/TSVD, and
  ``scipy.optimize.least_squares``), vectorised over poses;
- :mod:`benchmarks.timing`: steady-state timing, compile time and peak memory;
- :mod:`benchmarks.blas_threads`: the OpenBLAS thread count both sides run with;
- :mod:`benchmarks.workloads`: the workloads W1-W4 of issue 5, jaxcal beside the baseline;
- :mod:`benchmarks.report`: the table, ``results.json``, ``RESULTS.md`` and the scaling plot;
- :mod:`benchmarks.__main__`: the command line.

Nothing here is imported by jaxcal, and importing this package imports neither NumPy nor JAX
(the command line sets the BLAS thread count before either loads).
"""
