"""Process-wide JAX settings.

- float64: calibration resolves micrometres over metres.
- XLA's CPU backend single-threaded in its Eigen pool (``--xla_cpu_multi_thread_eigen=false``),
  unless ``XLA_FLAGS`` already sets it, and OpenBLAS single-threaded
  (``OPENBLAS_NUM_THREADS=1``) unless set: jaxcal's programs are many small batched linear-algebra
  operations, which the pool splits into work items that wait for each other. With another
  busy process on a 2-core machine a vmapped identification batch ran 4-9x slower with the
  pool on (0.75-7.3 s against 0.8 s, ``benchmarks`` and a reproduce stage, measured here);
  the test suite's parallel workers are such processes. On an idle machine either setting
  gave the same times (a tracker case's batched stages, 2.6-3.1 s in all three settings). Both
  take effect only if jaxcal is imported before any JAX computation (and, for OpenBLAS,
  before NumPy); set the variables yourself to choose otherwise.
"""

import os
import sys

_EIGEN_FLAG = "--xla_cpu_multi_thread_eigen"
if _EIGEN_FLAG not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + f" {_EIGEN_FLAG}=false").strip()
if "numpy" not in sys.modules:
    # XLA's CPU LAPACK calls go through SciPy's OpenBLAS, whose own thread pool clashed with
    # XLA's in the same way: under load one small SVD took 0.4 s instead of 0.8 ms
    # (benchmarks/README.md). Only effective before NumPy is first imported.
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
